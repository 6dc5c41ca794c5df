"""Traced programs kept beside the compile cache (:mod:`jaxvib.evaluate.programs`): a second
process loads them instead of tracing, computes the same bits, and a changed key, source or
argument is a new entry, never a stale one."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvib.compile_cache import CacheWarning
from jaxvib.evaluate import programs
from jaxvib.evaluate.programs import SUFFIX, Program


def _modes(tmp_path, *flags) -> tuple[dict, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAXVIB_", "JAX_"))}
    env.update(JAXVIB_CACHE_DIR=str(tmp_path / "cache"), JAX_LOG_COMPILES="1")
    env["TF_CPP_MIN_LOG_LEVEL"] = "0"
    done = subprocess.run(
        [sys.executable, "-m", "jaxvib", "modes", "--json", *flags],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout), done.stderr


@pytest.mark.slow
def test_a_second_process_loads_the_programs_and_computes_the_same(tmp_path):
    """`jaxvib modes` twice on one cache: the first traces and stores its program, the second
    (a fresh process, so jaxlib's LAPACK kernels are loaded by the module, not by a trace)
    traces nothing and prints the same numbers."""
    first, log1 = _modes(tmp_path)
    stored = sorted((tmp_path / "cache").rglob(f"*{SUFFIX}"))
    assert len(stored) == 1  # the one program of one batch shape
    second, log2 = _modes(tmp_path)
    assert second == first
    assert "Finished tracing + transforming evaluate_one" in log1
    assert "Finished tracing + transforming evaluate_one" not in log2
    assert sorted((tmp_path / "cache").rglob(f"*{SUFFIX}")) == stored


def _double(x, p):
    return {"y": 2.0 * sum(x.values()) + p}


def test_a_program_is_stored_once_and_loaded_without_tracing(tmp_path, monkeypatch):
    monkeypatch.setattr(programs, "store_dir", lambda: tmp_path)
    args = ({"a": np.arange(4.0)}, np.float64(1.0))
    first = Program(jax.jit(_double), "test|double")
    assert np.array_equal(first(*args)["y"], 2.0 * np.arange(4.0) + 1.0)
    assert len(list(tmp_path.glob(f"*{SUFFIX}"))) == 1

    def no_trace(*_a, **_k):
        raise AssertionError("traced although stored")

    monkeypatch.setattr(programs.export, "export", no_trace)
    again = Program(jax.jit(_double), "test|double")
    assert np.array_equal(again(*args)["y"], first(*args)["y"])
    assert again.compilations() == 1


def test_every_key_part_names_its_own_entry(tmp_path, monkeypatch):
    monkeypatch.setattr(programs, "store_dir", lambda: tmp_path)
    Program(jax.jit(_double), "test|double")({"a": np.arange(4.0)}, np.float64(1.0))
    Program(jax.jit(_double), "test|other")({"a": np.arange(4.0)}, np.float64(1.0))
    Program(jax.jit(_double), "test|double")({"a": np.arange(5.0)}, np.float64(1.0))
    Program(jax.jit(_double), "test|double")({"b": np.arange(4.0)}, np.float64(1.0))
    assert len(list(tmp_path.glob(f"*{SUFFIX}"))) == 4
    programs.source_digest.cache_clear()
    monkeypatch.setattr(programs, "source_digest", lambda: "another source")
    Program(jax.jit(_double), "test|double")({"a": np.arange(4.0)}, np.float64(1.0))
    assert len(list(tmp_path.glob(f"*{SUFFIX}"))) == 5


def test_without_a_key_nothing_is_stored(tmp_path, monkeypatch):
    monkeypatch.setattr(programs, "store_dir", lambda: tmp_path)
    out = Program(jax.jit(_double), None)({"a": np.arange(3.0)}, np.float64(0.5))
    assert np.array_equal(out["y"], 2.0 * np.arange(3.0) + 0.5)
    assert not list(tmp_path.iterdir())


def test_a_damaged_entry_is_traced_again_and_replaced(tmp_path, monkeypatch):
    monkeypatch.setattr(programs, "store_dir", lambda: tmp_path)
    args = ({"a": np.arange(4.0)}, np.float64(1.0))
    Program(jax.jit(_double), "test|double")(*args)
    (entry,) = tmp_path.glob(f"*{SUFFIX}")
    entry.write_bytes(b"not a program")
    with pytest.warns(CacheWarning, match="no jaxvib checksum"):
        out = Program(jax.jit(_double), "test|double")(*args)
    assert np.array_equal(out["y"], 2.0 * np.arange(4.0) + 1.0)
    assert entry.read_bytes() != b"not a program"


def test_the_stored_call_computes_what_the_function_does(tmp_path, monkeypatch):
    """A LAPACK call (eigh) through the exported module: the eigenvalues of the plain jit."""
    monkeypatch.setattr(programs, "store_dir", lambda: tmp_path)
    a = np.random.default_rng(0).normal(size=(3, 5, 5))
    a = a @ np.swapaxes(a, 1, 2) + 5 * np.eye(5)

    def fn(m):
        return jnp.linalg.eigh(m)[0]

    got = Program(jax.jit(fn), "test|eigh")(a)
    np.testing.assert_allclose(np.asarray(got), np.linalg.eigvalsh(a), rtol=1e-12)


def test_only_registered_models_and_text_rules_get_a_key():
    from jaxvib.core.mlrf import parse_rule
    from jaxvib.evaluate.compiled import program_key
    from jaxvib.models import HOWITZER

    rule = parse_rule("longitudinal", HOWITZER)
    key = program_key(HOWITZER, "absolute", rule, {"K_t": {"K_t": 0.0}}, 23, True, False)
    assert key is not None and "rule=compliance:ph_Tg" in key and "K_t" in key
    import dataclasses

    copy = dataclasses.replace(HOWITZER)  # equal, but not the registered object
    assert program_key(copy, "absolute", rule, {}, 23, True, False) is None
    mac = parse_rule("longitudinal-mac", HOWITZER)
    assert program_key(HOWITZER, "absolute", mac, {}, 23, True, False) is None


@pytest.mark.slow
def test_a_batch_split_over_two_devices_compiles_its_program_once(tmp_path):
    """A fresh process with two devices and an empty cache evaluates one batch split over
    both: the second device loads the first one's executable from the compile cache (one
    entry of the program), and the rows equal those of the whole batch on one device."""
    code = """
import json, pathlib, numpy as np
import jaxvib, jax
cache = pathlib.Path(jaxvib.configure()["compile_cache"])
from jaxvib.evaluate import BatchEvaluator
from jaxvib.evaluate.devices import fetch
from jaxvib.study import default_study
study = default_study().replace(n_samples=64, chunk_size=64)
fn = BatchEvaluator(study)._compiled.program
x = study.sample_inputs(0, 64)
p = {k: np.float64(v) for k, v in study.parameters.items()}
force = np.full(64, -1, dtype=np.int32)
split = fetch(fn(x, p, force))
entries = [f.name for f in cache.rglob("jit_call-*-cache")]
plain = jax.device_get(fn.plain(x, p, force))
same = all(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True) for a, b in
           zip(jax.tree_util.tree_leaves(split), jax.tree_util.tree_leaves(plain)))
print(json.dumps({"devices": jax.local_device_count(), "same": same, "entries": entries}))
"""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAXVIB_", "JAX_"))}
    env.update(JAXVIB_CACHE_DIR=str(tmp_path / "cache"), JAXVIB_CPU_DEVICES="2")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout)
    assert out["devices"] == 2 and out["same"]
    # the slices' program (32 rows), compiled on one device and loaded on the other
    assert len(out["entries"]) == 1, out["entries"]
