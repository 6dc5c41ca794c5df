"""The scripts in examples/ run as a user runs them (a fresh interpreter in an empty folder)
and do what their docstrings say. Each compiles the model: slow."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import jaxvib

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SRC = Path(jaxvib.__file__).resolve().parents[1]  # the jaxvib these tests import


def _run(tmp_path: Path, script: str, *args: str) -> str:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
    }
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args], cwd=tmp_path, env=env,
        capture_output=True, text=True, timeout=280,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


@pytest.mark.slow
def test_run_and_read_in_pandas_resumes(tmp_path):
    out = _run(tmp_path, "run_and_read.py", "run")
    assert "computed 2 chunk(s)" in out and "rows usable" in out
    again = _run(tmp_path, "run_and_read.py", "run")
    assert "computed 0 chunk(s)" in again


@pytest.mark.slow
def test_sensitivity_of_a_custom_study(tmp_path):
    out = _run(tmp_path, "custom_sensitivity.py", "32", "s.png")
    assert "study of K_S, K_t, m_dv" in out and "ST_conf" in out
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_add_a_model(tmp_path):
    out = _run(tmp_path, "add_a_model.py")  # the script asserts the closed-form frequency
    assert "MLRF" in out and "closed form" in out
