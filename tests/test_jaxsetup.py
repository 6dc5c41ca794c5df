"""jaxvib's JAX configuration: nothing at import, configure() explicit and idempotent, and a
persistent compilation cache that a second process hits instead of compiling.

Each check runs in a fresh interpreter (this test process configured JAX at start-up), with
a temporary cache root (``JAXVIB_CACHE_DIR``), never the user's."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from jaxvib import jaxsetup
from jaxvib.jaxsetup import ENV_CACHE_DIR, ENV_NO_CACHE


def _python(code: str, tmp_path, **env) -> subprocess.CompletedProcess:
    full = {k: v for k, v in os.environ.items() if not k.startswith(("JAXVIB_", "JAX_"))}
    full.update({"JAXVIB_CACHE_DIR": str(tmp_path / "cache"), **env})
    return subprocess.run(
        [sys.executable, "-c", code], env=full, capture_output=True, text=True, timeout=240
    )


def test_import_leaves_jax_alone(tmp_path):
    code = (
        "import sys, json, jaxvib\n"
        "loaded = 'jax' in sys.modules\n"
        "import jax\n"
        "print(json.dumps({'loaded': loaded, 'x64': jax.config.jax_enable_x64,\n"
        "  'devices': jax.config.jax_num_cpu_devices,\n"
        "  'cache': jax.config.jax_compilation_cache_dir,\n"
        "  'dir': [n for n in ('run_study', 'read_results', 'study_sensitivity', 'configure')\n"
        "          if n in dir(jaxvib)]}))"
    )
    out = _python(code, tmp_path)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got == {
        "loaded": False,
        "x64": False,
        "devices": -1,
        "cache": None,
        "dir": ["run_study", "read_results", "study_sensitivity", "configure"],
    }


def test_configure_is_explicit_and_idempotent(tmp_path):
    code = (
        "import json, jaxvib, jax, jax.numpy as jnp\n"
        "first = jaxvib.configure(); second = jaxvib.configure()\n"
        "print(json.dumps({'same': first == second, 'first': first,\n"
        "  'dtype': str(jnp.ones(1).dtype), 'devices': jax.local_device_count(),\n"
        "  'cache': jax.config.jax_compilation_cache_dir}))"
    )
    out = _python(code, tmp_path, JAXVIB_CPU_DEVICES="2")
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["same"] and got["dtype"] == "float64" and got["devices"] == 2
    assert got["first"]["compile_cache"] == got["cache"]
    assert got["cache"].startswith(str(tmp_path / "cache" / "xla-jax"))


def test_the_cache_can_be_turned_off(tmp_path):
    code = (
        "import json, jaxvib, jax\n"
        "print(json.dumps([jaxvib.configure(), jax.config.jax_compilation_cache_dir]))"
    )
    out = _python(code, tmp_path, JAXVIB_NO_COMPILE_CACHE="1")
    assert out.returncode == 0, out.stderr
    applied, where = json.loads(out.stdout)
    assert applied["compile_cache"] is None and where is None
    bad = _python(code, tmp_path, JAXVIB_NO_COMPILE_CACHE="yes")
    assert bad.returncode != 0
    assert "JAXVIB_NO_COMPILE_CACHE must be 0 or 1; got 'yes'" in bad.stderr


def test_an_unwritable_cache_root_warns_and_compiles_without(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    code = "import json, jaxvib; print(json.dumps(jaxvib.configure()))"
    out = _python(code, tmp_path, JAXVIB_CACHE_DIR=str(tmp_path / "file"))
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["compile_cache"] is None
    assert "compiling without it" in out.stderr


def test_the_cli_flag_turns_the_cache_off(tmp_path):
    code = (
        "from jaxvib.cli import app\n"
        "app(['--no-compile-cache', 'cache', 'info', '--json'], standalone_mode=False)"
    )
    out = _python(code, tmp_path)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["disabled"] is True


def test_cache_folder_is_keyed_by_versions_and_cpu(monkeypatch, tmp_path):
    from importlib.metadata import version

    monkeypatch.setenv("JAXVIB_CACHE_DIR", str(tmp_path))
    path = jaxsetup.cache_dir()
    assert path.parent == tmp_path
    assert path.name == (
        f"xla-jax{version('jax')}-jaxlib{version('jaxlib')}-{jaxsetup.cpu_flags_hash()}"
    )
    assert len(jaxsetup.cpu_flags_hash()) == 12


def test_cache_info_and_clear_touch_only_jaxvib_folders(monkeypatch, tmp_path):
    monkeypatch.setenv("JAXVIB_CACHE_DIR", str(tmp_path))
    current = jaxsetup.cache_dir()
    current.mkdir()
    (current / "abc-cache").write_bytes(b"x" * 100)
    (current / "abc-atime").write_bytes(b"t")
    old = tmp_path / "xla-jax0.0.1-jaxlib0.0.1-000000000000"
    old.mkdir()
    (old / "def-cache").write_bytes(b"y" * 10)
    mine = tmp_path / "notes.txt"  # the root may be a folder the user keeps other files in
    mine.write_text("keep")
    rows = jaxsetup.cache_listing()
    assert [(r["current"], r["entries"], r["bytes"]) for r in rows] == [
        (True, 1, 101),
        (False, 1, 10),
    ]
    removed = jaxsetup.clear_caches()
    assert sorted(r["path"] for r in removed) == sorted([str(current), str(old)])
    assert not current.exists() and not old.exists() and mine.read_text() == "keep"


COUNT_COMPILES = """
import collections, json, sys
import jax, jax.monitoring
events = collections.Counter()
jax.monitoring.register_event_listener(lambda event, **kw: events.update([event]))
from jaxvib.cli import app
try:
    app(["run", "-n", "32", "-c", "32", "--out", sys.argv[1], "--no-progress"])
except SystemExit as exc:
    assert not exc.code, exc.code
finally:
    keys = ("compile_requests_use_cache", "cache_hits", "cache_misses")
    got = {k: events[f"/jax/compilation_cache/{k}"] for k in keys}
    got.update(x64=jax.config.jax_enable_x64, devices=jax.local_device_count())
    print(json.dumps(got), file=sys.stderr)
"""


def _run_counting(tmp_path, out: str) -> dict:
    full = {k: v for k, v in os.environ.items() if not k.startswith(("JAXVIB_", "JAX_"))}
    full["JAXVIB_CACHE_DIR"] = str(tmp_path / "cache")
    done = subprocess.run(
        [sys.executable, "-c", COUNT_COMPILES, str(tmp_path / out)],
        env=full,
        capture_output=True,
        text=True,
        timeout=280,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stderr.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_second_run_compiles_nothing(tmp_path):
    """The default study run twice in two fresh processes on one cache: the first compiles
    and writes entries, and its only hits are the devices after the first loading the
    evaluator the first compiled; every compile request of the second is a cache hit (JAX's
    own monitoring events: a miss is an XLA compile); the run computed in float64 on one
    device per core."""
    first = _run_counting(tmp_path, "run1")
    # run configures JAX itself (in run_study, after reading the study)
    assert first["x64"] is True and first["devices"] == len(os.sched_getaffinity(0))
    assert first["compile_requests_use_cache"] > 0 and first["cache_hits"] == first["devices"] - 1
    assert first["cache_misses"] + first["cache_hits"] == first["compile_requests_use_cache"]
    second = _run_counting(tmp_path, "run2")
    assert second["cache_misses"] == 0
    assert second["cache_hits"] == second["compile_requests_use_cache"] > 0


def test_cache_commands(monkeypatch, tmp_path):
    from typer.testing import CliRunner

    from jaxvib.cli import app

    monkeypatch.setenv("JAXVIB_CACHE_DIR", str(tmp_path))
    (jaxsetup.cache_dir()).mkdir()
    (jaxsetup.cache_dir() / "k-cache").write_bytes(b"z" * 2048)
    (jaxsetup.cache_dir() / "programs").mkdir()
    (jaxsetup.cache_dir() / "programs" / "p.exported").write_bytes(b"")
    runner = CliRunner()
    info = runner.invoke(app, ["cache", "info", "--json"])
    assert info.exit_code == 0, info.output
    got = json.loads(info.stdout)
    assert got["root"] == str(tmp_path) and got["disabled"] is False
    rows = [(r["current"], r["entries"], r["programs"], r["bytes"]) for r in got["caches"]]
    assert rows == [(True, 1, 1, 2048)]
    text = runner.invoke(app, ["cache", "info"]).stdout
    assert "this jax and CPU): 1 entries, 1 traced programs, 2.0 KiB" in text
    cleared = runner.invoke(app, ["cache", "clear"])
    assert cleared.exit_code == 0 and "removed 1 cache folder(s), 2.0 KiB" in cleared.stdout
    assert not jaxsetup.cache_dir().exists()


def test_the_cli_loads_lapack_without_scipy_linalg():
    """A computing command's process loads scipy's LAPACK pointer modules by their files:
    an eigensolve is right without scipy.linalg imported, and scipy.linalg imports and
    solves afterwards."""
    code = """
import sys, numpy as np
from jaxvib.jaxsetup import configure, load_lapack_pointers
load_lapack_pointers()
configure()
import jax.numpy as jnp
w = np.asarray(jnp.linalg.eigh(jnp.array([[2.0, 1.0], [1.0, 2.0]]))[0])
print(w.tolist(), "scipy.linalg" in sys.modules)
import scipy.linalg
print(scipy.linalg.eigh(np.array([[2.0, 1.0], [1.0, 2.0]]), eigvals_only=True).tolist())
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    first, second = done.stdout.splitlines()
    assert first == "[1.0, 3.0] False"
    assert second == "[1.0, 3.0]"


API_SCRIPT = """
import jax  # first, as a script may: jaxlib's C++ log is loaded before jaxvib configures it
import jaxvib
from jaxvib.evaluate import analyse, cache
from jaxvib.models import MODELS

m = MODELS["halfcar"]
print(analyse(m, m.reference_parameters().values).mlrf_hz)
cache._CACHE.clear()  # forget the compiled programs in memory: the next call loads them from
jax.clear_caches()  # the compile cache on disk, which is what XLA warns about
print(analyse(m, m.reference_parameters().values).mlrf_hz)
"""


def test_an_api_script_prints_no_xla_warning(tmp_path):
    """XLA logs a warning on each compile-cache load; a script that imports JAX before jaxvib
    must not get it on its stderr. The same script with TF_CPP_MIN_LOG_LEVEL=0 (the user asks
    for warnings) shows that this jaxlib does log one, so the test can fail."""
    env = {k: v for k, v in os.environ.items() if k not in ("TF_CPP_MIN_LOG_LEVEL", ENV_NO_CACHE)}
    env[ENV_CACHE_DIR] = str(tmp_path / "cache")

    def run(**extra):
        out = subprocess.run([sys.executable, "-c", API_SCRIPT], env={**env, **extra},
                             capture_output=True, text=True, timeout=120)  # fmt: skip
        assert out.returncode == 0, out.stderr
        return out.stderr

    quiet = run()  # compiles, then loads from the compile cache
    loud = run(TF_CPP_MIN_LOG_LEVEL="0")
    assert "pjrt_executable" not in quiet and not re.search(r"^W\d{4} ", quiet, re.M), quiet
    if "Assume version compatibility" not in loud:
        pytest.skip("this jaxlib logs no warning on a compile-cache load")
