"""The issue's compile-cache repros through the CLI (issue 28, G1 G4 G5 G6 and the moved
cache): each command runs in a fresh process (``python -m jaxvib``, so the console entry's
one-line warning format is the one tested) on a copy of a cache filled once per module, and
must print the right numbers with rc 0 and at most one ``warning:`` line per bad entry."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from jaxvib.compile_cache import JAX_SUFFIX, unseal
from jaxvib.evaluate.programs import SUFFIX

# about ten fresh processes, four of them compiling: the same checks run in process, on small
# programs, in tests/test_compile_cache.py
pytestmark = pytest.mark.slow

MODES = ("modes", "--model", "halfcar", "--json")
RULE_A, RULE_B = "body-pitch", "body-bounce"  # two studies that differ only in their rule


def _env(root) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAXVIB_", "JAX_"))}
    env["JAXVIB_CACHE_DIR"] = str(root)
    return env


def _jaxvib(root, *argv, code: str | None = None) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "jaxvib", *argv] if code is None else [
        sys.executable, "-c", code, *argv]  # fmt: skip
    done = subprocess.run(command, env=_env(root), capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    return done


def _warnings(stderr: str) -> list[str]:
    """The `warning:` lines of stderr, each about the compile cache; no line of stderr
    names a source file or a warning class (Python's own warning format)."""
    for line in stderr.splitlines():
        assert ".py:" not in line and "Warning" not in line, line
    lines = [line for line in stderr.splitlines() if line.startswith("warning:")]
    for line in lines:
        assert line.startswith("warning: compile cache"), line
    return lines


def _folder(root):
    (folder,) = [p for p in root.iterdir() if p.name.startswith("xla-")]
    return folder


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    """Two caches, each filled by one `modes` run of its rule, and the outputs."""
    out = {}
    for rule in (RULE_A, RULE_B):
        root = tmp_path_factory.mktemp(f"cache-{rule}")
        done = _jaxvib(root, *MODES, "--rule", rule)
        assert not _warnings(done.stderr)
        out[rule] = (root, json.loads(done.stdout))
    assert out[RULE_A][1] != out[RULE_B][1]
    return out


def _copy(filled, rule, tmp_path):
    root = tmp_path / "cache"
    shutil.copytree(filled[rule][0], root, symlinks=True)
    return root


def test_study_b_program_over_study_a_name(filled, tmp_path):
    """G1's repro: B's program copied over A's file name; A again gives A's numbers, one
    warning line naming the entry, and the entry replaced (a third run warns no more)."""
    root = _copy(filled, RULE_A, tmp_path)
    (a,) = (_folder(root) / "programs").glob(f"*{SUFFIX}")
    (b,) = (_folder(filled[RULE_B][0]) / "programs").glob(f"*{SUFFIX}")
    shutil.copyfile(b, a)
    done = _jaxvib(root, *MODES, "--rule", RULE_A)
    assert json.loads(done.stdout) == filled[RULE_A][1]
    (line,) = _warnings(done.stderr)
    assert a.name in line and "checksum mismatch" in line
    again = _jaxvib(root, *MODES, "--rule", RULE_A)
    assert json.loads(again.stdout) == filled[RULE_A][1] and not _warnings(again.stderr)


@pytest.mark.parametrize("damage", ["fifo", "truncated"])
def test_damaged_jax_entries_warn_and_are_replaced(filled, tmp_path, damage):
    """G5 (a FIFO at a JAX entry's name: `run` hung on it) and G6 (an entry cut short: a raw
    UserWarning and a full compile on every later run), every entry so damaged: one line per
    entry, the right numbers, every entry replaced, and the next run loads them without a
    word."""
    root = _copy(filled, RULE_A, tmp_path)
    entries = sorted(_folder(root).glob(f"*{JAX_SUFFIX}"))
    assert entries
    for entry in entries:
        if damage == "fifo":
            entry.unlink()
            os.mkfifo(entry)
        else:
            entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])
    done = _jaxvib(root, *MODES, "--rule", RULE_A)
    assert json.loads(done.stdout) == filled[RULE_A][1]
    lines = _warnings(done.stderr)
    assert sorted(line.split()[4].rstrip(":") for line in lines) == sorted(map(str, entries))
    for entry in entries:
        assert unseal(entry.name, entry.read_bytes())[0] is not None
    again = _jaxvib(root, *MODES, "--rule", RULE_A)
    assert not _warnings(again.stderr)


COUNT = """
import collections, json, sys
import jax.monitoring
events = collections.Counter()
jax.monitoring.register_event_listener(lambda event, **kw: events.update([event]))
from jaxvib.cli import app
try:
    app(sys.argv[1:])
except SystemExit as exc:
    assert not exc.code, exc.code
print(json.dumps({k: events[f"/jax/compilation_cache/{k}"] for k in ("cache_hits",
                  "cache_misses")}), file=sys.stderr)
"""


def test_a_moved_cache_compiles_nothing(filled, tmp_path):
    """JAXVIB_CACHE_DIR pointed at a copy of a cache: every compile is a hit (JAX's options
    named a GPU autotuning folder inside the cache, and its key hashed that path)."""
    root = _copy(filled, RULE_A, tmp_path)
    done = _jaxvib(root, *MODES, "--rule", RULE_A, code=COUNT)
    counts = json.loads(done.stderr.strip().splitlines()[-1])
    assert counts["cache_misses"] == 0 and counts["cache_hits"] > 0, counts


def test_programs_a_regular_file(tmp_path):
    """G4: `programs` is a regular file in a cache of no study yet. `run` computes and exits 0
    (it exited 2 blaming the run directory), `modes` prints its numbers (it gave an OSError
    traceback); each warns in one line that the folder cannot be written."""
    root = tmp_path / "cache"
    done = _jaxvib(root, "cache", "info", "--json")
    current = next(c for c in json.loads(done.stdout)["caches"] if c["current"])
    os.makedirs(current["path"])
    with open(os.path.join(current["path"], "programs"), "w") as fh:
        fh.write("not a folder")
    out = tmp_path / "run"
    run = _jaxvib(root, "run", "--model", "halfcar", "-n", "64", "-c", "64", "--out", str(out),
                  "--no-progress", "--json")  # fmt: skip
    assert json.loads(run.stdout)
    (line,) = _warnings(run.stderr)
    assert "cannot be written" in line and "programs" in line
    assert sorted(p.name for p in out.glob("*.parquet"))
    modes = _jaxvib(root, *MODES)
    assert json.loads(modes.stdout)["mlrf_hz"] > 0
    (line,) = _warnings(modes.stderr)
    assert "cannot be written" in line
