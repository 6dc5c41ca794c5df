"""What an installed wheel needs: the license, a jax range that excludes the release that
hangs, and the docs the help texts point to (shipped as jaxvib/docs, found by `jaxvib docs`)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from packaging.specifiers import SpecifierSet
from typer.testing import CliRunner

from jaxvib.cli import app

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_license_is_spdx_with_its_file():
    assert PROJECT["project"]["license"] == "MIT"
    assert "MIT License" in (ROOT / "LICENSE").read_text()
    build = SpecifierSet(PROJECT["build-system"]["requires"][0].removeprefix("setuptools"))
    assert "76.9" not in build and "77" in build  # SPDX license expressions need >= 77


def test_jax_is_a_range_that_stops_before_the_release_that_hangs():
    deps = {
        d.split(">")[0].split("=")[0].split("<")[0]: d for d in PROJECT["project"]["dependencies"]
    }
    for name in ("jax", "jaxlib"):
        spec = SpecifierSet(deps[name].removeprefix(name))
        assert "0.9.2" in spec and "0.10.0" not in spec and "0.10.2" not in spec


def test_the_docs_ship_and_jaxvib_docs_finds_them():
    tool = PROJECT["tool"]["setuptools"]
    assert tool["package-dir"]["jaxvib.docs"] == "docs" and "jaxvib.docs" in tool["packages"]
    assert "*.md" in tool["package-data"]["jaxvib.docs"]
    result = CliRunner().invoke(app, ["docs"])
    assert result.exit_code == 0, result.output
    folder = Path(result.stdout.splitlines()[0])
    assert (folder / "model.md").is_file() and "model.md" in result.stdout
