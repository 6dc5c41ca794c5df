"""Small commands start without JAX: ``--version``, ``--help``, ``params``, ``cache info``,
``docs``, ``summary`` and the refusal of a bad study file, each in a fresh interpreter (the model
names, parameters and rule grammar they need load without JAX)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from synthetic_run import write_fake_run

from jaxvib.study import default_study

RUN_CLI = """
import sys
from jaxvib.cli import app
code = None
try:
    app(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print("jax loaded:", "jax" in sys.modules, "rc:", code, file=sys.stderr)
"""


def _fresh(code: str, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "JAXVIB_NO_COMPILE_CACHE"}
    return subprocess.run(
        [sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, timeout=120
    )


def test_the_core_names_load_without_jax():
    code = "import sys, jaxvib.models, jaxvib.core.mlrf, jaxvib.study; print('jax' in sys.modules)"
    out = _fresh(code)
    assert out.stdout.strip() == "False", out.stderr


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    study = default_study().replace(n_samples=300, chunk_size=100)
    return write_fake_run(study, tmp_path_factory.mktemp("small") / "run")


@pytest.mark.parametrize(
    "args, rc",
    [(["--version"], 0), (["--help"], 0), (["params"], 0), (["cache", "info"], 0), (["docs"], 0)],
)
def test_small_command_starts_without_jax(args, rc):
    out = _fresh(RUN_CLI, *args)
    assert out.stderr.strip().splitlines()[-1] == f"jax loaded: False rc: {rc}", out.stderr


@pytest.mark.parametrize("args", [["--version"], ["--help"], ["params"]])
def test_version_help_and_params_start_without_numpy(args):
    """numpy is most of their start-up: only the commands that compute load it."""
    code = RUN_CLI.replace('"jax loaded:", "jax" in', '"numpy loaded:", "numpy" in')
    out = _fresh(code, *args)
    assert out.stderr.strip().splitlines()[-1] == "numpy loaded: False rc: 0", out.stderr


def test_summary_starts_without_jax(run_dir):
    out = _fresh(RUN_CLI, "summary", str(run_dir))
    assert "N = 300" in out.stdout
    assert out.stderr.strip().splitlines()[-1] == "jax loaded: False rc: 0", out.stderr


def test_writing_parts_and_summarising_them_load_no_pandas(tmp_path):
    """pandas is a second of a run's start-up: writing a run's parts and its summary (what
    ``jaxvib run`` does besides computing) never import it."""
    code = (
        "import sys\n"
        "from synthetic_run import write_fake_run\n"
        "from jaxvib.cli import app\n"
        "from jaxvib.study import default_study\n"
        "study = default_study().replace(n_samples=300, chunk_size=100)\n"
        f"write_fake_run(study, {str(tmp_path / 'run')!r})\n"
        "try:\n"
        f"    app(['summary', {str(tmp_path / 'run')!r}])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print('pandas loaded:', 'pandas' in sys.modules, file=sys.stderr)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), *sys.path])}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert "N = 300" in out.stdout, out.stderr
    assert out.stderr.strip().splitlines()[-1] == "pandas loaded: False", out.stderr


def test_a_bad_study_is_refused_without_jax(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[study]\nn_sample = 10\n")
    out = _fresh(RUN_CLI, "run", str(bad), "--out", str(tmp_path / "out"))
    assert "unknown key 'n_sample'" in out.stderr
    assert out.stderr.strip().splitlines()[-1] == "jax loaded: False rc: 2", out.stderr
