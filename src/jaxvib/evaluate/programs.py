"""Compiled programs traced once per machine: each jitted batch function runs through
``jax.export``, and its exported (traced and lowered) module is kept beside the compile cache.

JAX's persistent compile cache keys an executable by the lowered module, so a process must
trace and lower its Python functions before it can find one; for the model's Hessians that
tracing costs more than the cached compile saves. A :class:`Program` exports its function on
the first call with a given argument signature, keeps the serialized module in
:func:`store_dir` under a key, and a later process deserializes it and calls it (its compile
then a cache hit). Every call goes through the exported module, stored or not, so rows do not
depend on whether the store was on (XLA fuses a module embedded in a call slightly
differently from the plain one: a share's last bit).

An entry's name is a sha256 over everything the traced module depends on: the source of
jaxvib and its data files, the jax and jaxlib versions, the x64 flag, XLA's flags (which
its compiled code, and so its known answer, depends on), the caller's key (model,
formulation, rule, inputs, outputs: what the function closes over) and the arguments' tree,
shapes, dtypes and placements. A changed source file or argument is a new entry, never a
stale program; a caller that cannot name what its function closes over (a model built outside
jaxvib's sources, a rule bound to reference shapes) passes ``key=None`` and is not stored.

Nothing stored is called unchecked (:mod:`jaxvib.evaluate.program_entries`): an entry is
sealed with a checksum over its name and content, and holds the arguments of the call that
created it and a digest of that call's outputs (computed by the traced module compiled
without reading the cache); a loaded program must reproduce those outputs bit for bit before
it is used, or it is traced again and replaced.
"""

from __future__ import annotations

import hashlib
import os
import threading
from functools import lru_cache
from importlib.metadata import version
from importlib.resources import files
from pathlib import Path

import jax
from jax import export

from jaxvib.compile_cache import fresh, writable
from jaxvib.core.modal import Modes
from jaxvib.evaluate.program_entries import known_answer, loaded, store
from jaxvib.jaxsetup import configure

export.register_namedtuple_serialization(Modes, serialized_name="jaxvib.core.modal.Modes")

SUFFIX = ".exported"


@lru_cache(maxsize=1)
def source_digest() -> str:
    """sha256 over jaxvib's Python sources and data files (path and content of each)."""
    h = hashlib.sha256()
    package = Path(__file__).resolve().parents[1]
    found = [(p.relative_to(package).as_posix(), p) for p in package.rglob("*.py")]
    data = files("jaxvib.data")
    found += [(f"data/{p.name}", Path(str(p))) for p in data.iterdir() if p.is_file()]
    for name, path in sorted(found):
        h.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def part_key(key: str | None, part: str) -> str | None:
    """The key of one part of a keyed program; None stays None."""
    return None if key is None else f"{key}|{part}"


def store_dir() -> Path | None:
    """Where exported programs are kept: ``programs/`` in the compile cache jaxvib configured,
    or None when the compile cache is off (then nothing is stored)."""
    cache = configure()["compile_cache"]
    return None if cache is None else Path(cache) / "programs"


def _signature(args) -> tuple:
    """The arguments' tree and each leaf's (shape, dtype, placement): hashable and cheap, as
    it is taken on every call; :func:`_signature_text` names an entry after it. An array on
    one device has no placement here: the module is the same whichever device runs it (the
    call compiles it once per device)."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    return (tree, *((getattr(a, "shape", ()), getattr(a, "dtype", type(a)), _placement(a))
                    for a in leaves))  # fmt: skip


def _placement(a):
    sharding = getattr(a, "sharding", None)
    return sharding if sharding is not None and len(sharding.device_set) > 1 else None


def _signature_text(signature: tuple) -> str:
    tree, *leaves = signature
    return "\n".join([str(tree), *(f"{shape}|{dtype}|{where}" for shape, dtype, where in leaves)])


class Program:
    """``fn(*args)`` (``fn`` a ``jax.jit`` function) called through its exported module, one
    export per argument signature, stored under ``key`` (None: kept in this process only)."""

    def __init__(self, fn, key: str | None):
        self._fn, self._key = fn, key
        self._calls: dict[tuple, object] = {}
        self._lock = threading.Lock()

    def __call__(self, *args):
        signature = _signature(args)
        call = self._calls.get(signature)
        if call is None:
            with self._lock:
                call = self._calls.get(signature)
                if call is None:
                    call, first = self._prepared(args, signature)
                    self._calls[signature] = call
                    if first is not None:  # this call's output, computed on the way
                        return first
        return call(*args)

    def compilations(self) -> int:
        """Compiled variants: one per argument signature called (each compiled once per
        device it runs on)."""
        return len(self._calls)

    def _prepared(self, args, signature: tuple) -> tuple:
        """(the jitted call of this signature, ``fn(*args)`` or None): the stored program
        where one passes its known-answer check, else traced and exported now (and stored,
        with its known answer, computed from a compile that read nothing from the cache)."""
        path = self._path(signature)
        if path is not None:
            call = loaded(path, signature, args)
            if call is not None:
                return call, None
        exported = export.export(self._fn)(*args)
        call = jax.jit(exported.call)
        if path is None or not writable(path.parent):  # nothing to store: compiled as usual
            return call, None
        with fresh():  # the known answer from a compile of the traced module, not the cache
            first = call(*args)
            answer = known_answer(first)
        store(path, exported, args, answer)
        return call, first

    def _path(self, signature: tuple) -> Path | None:
        if self._key is None:
            return None
        folder = store_dir()
        if folder is None:
            return None
        # XLA's flags change the compiled code's last bits: a program's known answer holds
        # for the flags it was compiled with, so each set of flags has entries of its own
        words = (
            source_digest(), version("jax"), version("jaxlib"), str(jax.config.jax_enable_x64),
            os.environ.get("XLA_FLAGS", ""), self._key, _signature_text(signature),
        )  # fmt: skip
        name = hashlib.sha256("\n\0".join(words).encode()).hexdigest()
        return folder / f"{name}{SUFFIX}"
