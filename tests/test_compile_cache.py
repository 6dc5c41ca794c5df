"""Nothing loaded from the compile cache changes a result (issue 28, G1 G2 G5 G6): the stored
programs and JAX's entries are sealed, read safely and replaced when they fail; a loaded
program passes its known-answer check. Each test replays one of the issue's repros on small
programs in this process; tests/test_cache_faults.py replays them through the CLI."""

from __future__ import annotations

import os
import shutil
import struct

import jax
import numpy as np
import pytest
from jax import export

from jaxvib import compile_cache
from jaxvib.compile_cache import CacheWarning, CheckedCache, seal, unseal
from jaxvib.evaluate import program_entries, programs
from jaxvib.evaluate.programs import SUFFIX, Program

ARGS = ({"a": np.arange(4.0), "b": np.linspace(1.0, 2.0, 4)}, np.float64(3.0))
CONSTANTS = (0.5, 2.0, 1.0, 1e-6)


def _rule_a(x, p):  # study A and study B differ only in their "rule"
    return {"y": 0.5 * x["a"] + 2.0 * x["b"] * p + 1.0 + 1e-6 * x["a"] * x["b"]}


def _rule_b(x, p):
    return {"y": 0.5 * x["a"] - 2.0 * x["b"] * p + 1.0 + 1e-6 * x["a"] * x["b"]}


def _expected(fn):
    return np.asarray(jax.jit(fn)(*ARGS)["y"])


@pytest.fixture
def store(tmp_path, monkeypatch):
    """Programs stored in a folder of the test's own; every warning counts afresh."""
    monkeypatch.setattr(programs, "store_dir", lambda: tmp_path)
    monkeypatch.setattr(compile_cache, "_WARNED", set())
    return tmp_path


def _entry(store, fn, key) -> tuple:
    before = set(store.glob(f"*{SUFFIX}"))
    Program(jax.jit(fn), key)(*ARGS)
    (path,) = set(store.glob(f"*{SUFFIX}")) - before
    return path


def _loads_right(fn, key, path, match: str, *, again: bool = True):
    """A new process's view (a new Program) of a bad entry: one warning naming it, the right
    rows, and the entry replaced by a good one (loaded next time without a warning)."""
    with pytest.warns(CacheWarning, match=match) as caught:
        out = Program(jax.jit(fn), key)(*ARGS)
    assert len(caught) == 1 and path.name in str(caught[0].message)
    assert "\n" not in str(caught[0].message)
    np.testing.assert_array_equal(np.asarray(out["y"]), _expected(fn))
    assert unseal(path.name, path.read_bytes())[0] is not None
    if not again:
        return
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        again = Program(jax.jit(fn), key)(*ARGS)
    np.testing.assert_array_equal(np.asarray(again["y"]), _expected(fn))


def test_a_seal_binds_name_and_every_bit():
    blob = seal("k-cache", b"payload \x00\x01 of an entry")
    assert unseal("k-cache", blob) == (b"payload \x00\x01 of an entry", "")
    assert unseal("other-cache", blob)[0] is None  # copied over another entry's name
    for byte in range(len(blob)):
        for bit in (0, 7):
            flipped = bytearray(blob)
            flipped[byte] ^= 1 << bit
            assert unseal("k-cache", bytes(flipped))[0] is None, (byte, bit)
    assert unseal("k-cache", blob[:-1])[0] is None and unseal("k-cache", blob[:20])[0] is None


def test_study_b_program_over_study_a_name_is_refused(store):
    """G1's repro: B's program copied over A's file name runs as A's no more."""
    a = _entry(store, _rule_a, "test|rule=a")
    b = _entry(store, _rule_b, "test|rule=b")
    shutil.copyfile(b, a)
    _loads_right(_rule_a, "test|rule=a", a, "checksum mismatch")


def test_a_swap_with_a_valid_seal_fails_the_known_answer(store):
    """B's module stored under A's name with A's creating call and answer, sealed anew (what a
    writer who knows the format can do): the loaded program's answer is B's, not A's."""
    a = _entry(store, _rule_a, "test|rule=a")
    exported_b = export.export(jax.jit(_rule_b))(*ARGS)
    answer_a = program_entries.known_answer(jax.jit(_rule_a)(*ARGS))
    program_entries.store(a, exported_b, ARGS, answer_a)
    _loads_right(_rule_a, "test|rule=a", a, "known answer differs")


@pytest.mark.parametrize("constant", CONSTANTS)
def test_one_bit_flips_of_a_float_constant(store, constant):
    """G1: a one-bit flip of a constant in the stored module, in the file (the seal fails)
    and re-sealed (the known answer fails): neither changes a row."""
    a = _entry(store, _rule_a, "test|rule=a")
    good = a.read_bytes()
    pattern = struct.pack("<d", constant)
    assert good.count(pattern) >= 1, "the constant is stored as its float64 bytes"
    at = good.index(pattern)
    flipped = bytearray(good)
    flipped[at] ^= 1  # its lowest mantissa bit
    a.write_bytes(bytes(flipped))
    _loads_right(_rule_a, "test|rule=a", a, "checksum mismatch")
    payload, _ = unseal(a.name, a.read_bytes())
    exported = export.deserialize(bytearray(_module_bytes(payload)))
    module = bytearray(exported.serialize())
    # its highest mantissa bit: a known answer sees what changes its designs' rows (a last
    # bit lost in the rounding of a larger term changes no row there; the seal catches it)
    module[module.index(pattern) + 6] ^= 0x08
    answer = program_entries.known_answer(jax.jit(_rule_a)(*ARGS))
    program_entries.store(a, export.deserialize(module), ARGS, answer)
    _loads_right(_rule_a, "test|rule=a", a, "known answer differs")


def _module_bytes(payload: bytes) -> bytes:
    import io

    with np.load(io.BytesIO(payload), allow_pickle=False) as z:
        return z["exported"].tobytes()


def test_one_byte_flips_of_a_program(store):
    """G2's repro: 20 one-byte flips over the whole file; every one is refused before the
    call (no JaxRuntimeError at the call, no `cache clear` needed)."""
    a = _entry(store, _rule_a, "test|rule=a")
    good = a.read_bytes()
    rng = np.random.default_rng(28)
    for i, at in enumerate(rng.choice(len(good), size=20, replace=False)):
        flipped = bytearray(good)
        flipped[at] ^= int(rng.integers(1, 256))
        a.write_bytes(bytes(flipped))
        compile_cache._WARNED.clear()
        _loads_right(_rule_a, "test|rule=a", a, "checksum mismatch", again=i == 19)


def test_a_program_that_does_not_run_is_replaced(store):
    """A sealed entry whose module does not take the call's arguments (another shape)."""
    a = _entry(store, _rule_a, "test|rule=a")
    other = ({"a": np.arange(5.0), "b": np.arange(5.0)}, np.float64(3.0))
    program_entries.store(a, export.export(jax.jit(_rule_a))(*other), ARGS, b"x" * 32)
    _loads_right(_rule_a, "test|rule=a", a, "does not load or run")


def test_a_fifo_at_a_program_name_neither_hangs_nor_stays(store):
    a = _entry(store, _rule_a, "test|rule=a")
    a.unlink()
    os.mkfifo(a)
    _loads_right(_rule_a, "test|rule=a", a, "not a regular file")


def test_a_store_that_cannot_be_written_warns_once(tmp_path, monkeypatch):
    """G4: `programs` a regular file (as root a read-only folder is writable, and a path
    under a file fails the same way for every user): the rows, one warning, no error."""
    (tmp_path / "programs").write_text("not a folder")
    monkeypatch.setattr(programs, "store_dir", lambda: tmp_path / "programs")
    monkeypatch.setattr(compile_cache, "_WARNED", set())
    with pytest.warns(CacheWarning, match="cannot be written") as caught:
        out = Program(jax.jit(_rule_a), "test|rule=a")(*ARGS)
        Program(jax.jit(_rule_b), "test|rule=b")(*ARGS)
    assert len(caught) == 1 and "programs" in str(caught[0].message)
    np.testing.assert_array_equal(np.asarray(out["y"]), _expected(_rule_a))


def _jax_entry(tmp_path, fn, *args):
    """The JAX cache entry the first compile of ``fn`` writes in this session's cache."""
    cache = jax.config.jax_compilation_cache_dir
    before = {p.name for p in os.scandir(cache)}
    expected = np.asarray(jax.jit(fn)(*args))
    new = [n for n in os.listdir(cache) if n not in before and n.endswith("-cache")]
    assert len(new) == 1, new
    return os.path.join(cache, new[0]), expected


def _recompiles_right(fn, args, path, expected, match: str):
    jax.clear_caches()
    with pytest.warns(CacheWarning, match=match) as caught:
        got = np.asarray(jax.jit(fn)(*args))
    assert len(caught) == 1 and os.path.basename(path) in str(caught[0].message)
    np.testing.assert_array_equal(got, expected)
    with open(path, "rb") as fh:
        assert unseal(os.path.basename(path), fh.read())[0] is not None  # replaced


@pytest.fixture
def fresh_warnings(monkeypatch):
    assert isinstance(_cache_object(), CheckedCache)
    monkeypatch.setattr(compile_cache, "_WARNED", set())


def _cache_object():
    from jax._src import compilation_cache

    jax.jit(lambda x: x + 0.125)(1.0)  # the cache object is built at the first compile
    return compilation_cache._cache


def test_a_truncated_jax_entry_is_replaced(tmp_path, fresh_warnings):
    """G6: an entry cut short (a full disk) warns once, compiles and is replaced."""
    fn = lambda x: x * 1.000028 + 6.0  # noqa: E731 - a module of this test's own
    path, expected = _jax_entry(tmp_path, fn, np.arange(3.0))
    with open(path, "r+b") as fh:
        fh.truncate(os.path.getsize(path) // 2)
    _recompiles_right(fn, (np.arange(3.0),), path, expected, "checksum mismatch")


def test_a_fifo_at_a_jax_entry_name_does_not_hang(tmp_path, fresh_warnings):
    """G5: a FIFO where an entry was; JAX's own cache blocked on it forever."""
    fn = lambda x: x * 1.000029 + 5.0  # noqa: E731
    path, expected = _jax_entry(tmp_path, fn, np.arange(3.0))
    os.unlink(path)
    os.mkfifo(path)
    _recompiles_right(fn, (np.arange(3.0),), path, expected, "not a regular file")


def test_a_swapped_jax_entry_is_refused(tmp_path, fresh_warnings):
    """Another module's executable at this entry's name (a wrong compiled program)."""
    fn = lambda x: x * 1.00003 + 4.0  # noqa: E731
    other = lambda x: x * 7.0  # noqa: E731
    path, expected = _jax_entry(tmp_path, fn, np.arange(3.0))
    path_other, _ = _jax_entry(tmp_path, other, np.arange(3.0))
    shutil.copyfile(path_other, path)
    _recompiles_right(fn, (np.arange(3.0),), path, expected, "checksum mismatch")


def test_an_unsealed_jax_entry_is_not_used(tmp_path, fresh_warnings):
    """An entry in JAX's own format (no seal: written by JAX itself or an older jaxvib)."""
    fn = lambda x: x * 1.000031 + 3.0  # noqa: E731
    path, expected = _jax_entry(tmp_path, fn, np.arange(3.0))
    with open(path, "rb") as fh:
        raw, _ = unseal(os.path.basename(path), fh.read())
    with open(path, "wb") as fh:
        fh.write(raw)
    _recompiles_right(fn, (np.arange(3.0),), path, expected, "no jaxvib checksum")


def test_a_jax_cache_that_cannot_be_written_never_fails(tmp_path, monkeypatch):
    monkeypatch.setattr(compile_cache, "_WARNED", set())
    (tmp_path / "file").write_text("x")
    cache = CheckedCache(tmp_path / "file" / "cache")
    with pytest.warns(CacheWarning, match="cannot be written"):
        cache.put("k", b"executable")
        cache.put("l", b"executable")
    assert cache.get("k") is None


def test_fresh_compiles_read_nothing(tmp_path):
    cache = CheckedCache(tmp_path)
    cache.put("k", b"executable")
    assert cache.get("k") == b"executable"
    with compile_cache.fresh():
        assert cache.get("k") is None
    assert cache.get("k") == b"executable"


def test_the_cli_prints_each_warning_on_one_line(monkeypatch):
    """The console entry point installs the warning format `warning: <text>`: one line, no
    source path (tests/test_cache_faults.py reads it from real commands' stderr)."""
    import warnings

    from jaxvib import cli

    monkeypatch.setattr(warnings, "formatwarning", warnings.formatwarning)
    monkeypatch.setattr(cli, "app", lambda: None)
    cli.main()
    text = warnings.formatwarning("an entry\n  of two lines", CacheWarning, "/src/x.py", 7)
    assert text == "warning: an entry of two lines\n"
