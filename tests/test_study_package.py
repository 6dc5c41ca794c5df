"""The study package: replace without TOML, _study.toml describing the run (targets written as
given, output_dir), growth of prefix-stable studies and bounded sizes."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from jaxvib import sampling
from jaxvib.study import (
    StudyError,
    default_study,
    load_study,
    parse_study_text,
    toml_io,
    toml_write,
)

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ROOT / "experiments" / "studies"


def test_default_study_takes_the_model_name():
    assert default_study("howitzer") == default_study()
    with pytest.raises(StudyError, match="nope"):
        default_study("nope")


def test_replace_is_dataclasses_replace_plus_validate(monkeypatch):
    s = default_study()

    def no_toml(*args, **kwargs):
        raise AssertionError("replace went through TOML")

    monkeypatch.setattr(toml_io, "parse_study_text", no_toml)
    monkeypatch.setattr(toml_write, "study_to_toml", no_toml)
    t = s.replace(seed=7, chunk_size=100)
    assert (t.seed, t.chunk_size) == (7, 100) and t.varied is s.varied
    with pytest.raises(StudyError, match=r"\[study\] chunk_size must be >= 1; got 0"):
        s.replace(chunk_size=0)
    with pytest.raises(StudyError, match=r"\[vary.K_t\] low must be < high"):
        bad = type(s.varied[1])("K_t", {"K_t": 0.0}, "uniform", {"low": 3.0, "high": 1.0})
        s.replace(varied=(s.varied[0], bad, *s.varied[2:]))


def test_shift_lists_stay_shift_lists():
    """zeta_fpB's nominal equals zeta_fp's (offset 0): it was once rewritten as ``same``."""
    s = default_study()
    assert s.inputs["zeta_fp"]["zeta_fpB"] == 0.0
    table = tomllib.loads(s.to_toml())["vary"]
    assert table["zeta_fp"]["shift"] == ["zeta_fpF", "zeta_fpB"] and "same" not in table["zeta_fp"]
    assert table["K_S"]["same"] == ["K_SM", "K_SB"]
    assert parse_study_text(s.to_toml(), source="again") == s


def test_every_way_of_giving_a_target_is_written_back_the_same_way():
    text = """
[study]
n_samples = 64
[vary.zeta_fp]
shift = ["zeta_fpB"]
offsets = { zeta_fpF = -1.03 }
distribution = "uniform"
low = 1.0
high = 3.0
"""
    s = parse_study_text(text, source="t.toml")
    written = tomllib.loads(s.to_toml())["vary"]["zeta_fp"]
    assert written["shift"] == ["zeta_fpB"]
    assert written["offsets"] == {"zeta_fpF": pytest.approx(-1.03, rel=0, abs=0)}
    assert parse_study_text(s.to_toml(), source="again") == s


def test_a_shift_whose_nominal_moved_is_written_as_its_offset():
    """After replace(parameters=...), a shift offset no longer follows from the nominal; the
    writer must keep the offset (the rows), not the word."""
    s = default_study()
    moved = s.replace(parameters={**s.parameters, "zeta_fpF": s.parameters["zeta_fpF"] + 0.5})
    again = parse_study_text(moved.to_toml(), source="again")
    assert again == moved and again.content_hash() == moved.content_hash()


def test_output_dir_of_a_run_directory(tmp_path):
    s = default_study()
    run = s.replace(output_dir=tmp_path / "elsewhere")
    assert run.output_dir == str(tmp_path / "elsewhere")
    assert run.content_hash() == s.content_hash()
    back = parse_study_text(run.to_toml(), source=str(tmp_path / "_study.toml"))
    assert back.output_dir == str(tmp_path / "elsewhere") and back == run
    with pytest.raises(StudyError, match="output_dir"):
        s.replace(output_dir=" ")


@pytest.mark.parametrize("design", ["mc", "sobol"])
def test_prefix_stable_designs_grow(design):
    n = 1000
    small = default_study().replace(design=design, n_samples=n)
    big = small.replace(n_samples=2 * n)
    assert small.prefix_stable and big.growth_refusal is None
    assert small.content_hash() == big.content_hash()
    a, b = small.sample_inputs(0, n), big.sample_inputs(0, n)
    for name in small.varied_names:
        np.testing.assert_array_equal(a[name], b[name])  # bit for bit


def test_lhs_does_not_grow_and_says_why():
    small = default_study().replace(design="lhs", n_samples=1000)
    big = small.replace(n_samples=2000)
    assert not small.prefix_stable
    assert small.content_hash() != big.content_hash()
    assert "n_samples" in small.growth_refusal and "Latin hypercube" in small.growth_refusal
    a, b = small.sample_inputs(0, 1000), big.sample_inputs(0, 1000)
    assert not np.array_equal(a["K_t"], b["K_t"])


BASE = '[study]\ndesign = "{design}"\nn_samples = {n}\n[vary.K_t]\ndistribution = "uniform"\n'
BASE += "low = 1e5\nhigh = 3e5\n"


@pytest.mark.parametrize(
    ("design", "n", "limit"),
    [("mc", "1e15", 2**40), ("lhs", 2**40 + 1, 2**40), ("sobol", 2**30 + 1, 2**30)],
)
def test_sizes_beyond_the_design_limit_are_refused_on_load(tmp_path, design, n, limit):
    path = tmp_path / "huge.toml"
    path.write_text(BASE.format(design=design, n=n))
    with pytest.raises(StudyError) as info:
        load_study(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: [study] n_samples must be <= {limit}"), msg
    assert design in msg and "got" in msg
    assert sampling.MAX_SAMPLES[design] == limit


def test_the_largest_sizes_are_accepted_and_sample_in_o_chunk():
    s = parse_study_text(BASE.format(design="mc", n=2**40), source="x")
    x = s.sample_inputs(2**40 - 3, 2**40)["K_t"]
    assert x.shape == (3,) and np.all((1e5 <= x) & (x <= 3e5))
    with pytest.raises(StudyError, match="n_samples must be <= 1099511627776"):
        s.replace(n_samples=2**40 + 1)
    assert parse_study_text(BASE.format(design="sobol", n=2**30), source="x").n_samples == 2**30


def test_study_package_has_no_import_circle():
    import ast

    pkg = ROOT / "src" / "jaxvib" / "study"
    for path in pkg.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith(("jaxvib.driver", "jaxvib.store")), path
    source = (ROOT / "src" / "jaxvib" / "sampling.py").read_text()
    assert "jaxvib.study" not in source.replace("jaxvib.study.Study.sample_inputs", "")
