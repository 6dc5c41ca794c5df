"""A traced program's entry in the compile cache, and the check it passes before it is used.

An entry (``programs/<name>.exported``, sealed by :mod:`jaxvib.compile_cache`: a sha256 over
its name and content) holds three things: the serialized ``jax.export`` module; the
arguments of the call that created it (its first call, real designs of the caller's); and
that call's *known answer*, a sha256 over every bit of its outputs, computed by the freshly
traced module compiled without reading the cache (:func:`jaxvib.compile_cache.fresh`).

:func:`loaded` checks an entry before anything calls it: the seal, then the module and the
compiled executable together: the loaded module is compiled (an executable from JAX's cache
where there is one, its seal checked too) and run on the stored arguments, and its outputs
must give the known answer bit for bit. The tolerance is zero on purpose: both runs are the
same StableHLO module compiled by the same XLA build with the same flags for the same CPU
features (the cache folder is keyed by them), and XLA CPU compiles and runs deterministically
there (rows are bit-identical across processes, executors and devices: the executor tests);
any difference is an entry that is not what its name says. An entry that fails warns once in
one line naming it and reads as absent: the caller traces the function again, compiles it
without the cache and replaces the entry (and the executable's entry). docs/trust.md says
what this does not catch.
"""

from __future__ import annotations

import hashlib
import io
from functools import lru_cache
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax import export

from jaxvib.compile_cache import read_entry, warn_once, write_entry


def known_answer(out) -> bytes:
    """sha256 over the tree, dtypes, shapes and bytes of every output of a call."""
    leaves, tree = jax.tree_util.tree_flatten(jax.device_get(out))
    h = hashlib.sha256(str(tree).encode())
    for leaf in leaves:
        a = np.ascontiguousarray(np.asarray(leaf))
        h.update(f"|{a.dtype.str}{a.shape}|".encode())
        h.update(a.tobytes())
    return h.digest()


def store(path: Path, exported: export.Exported, args, answer: bytes) -> bool:
    """Write the entry of ``exported``, created by the call ``args`` whose outputs gave
    ``answer`` (a cache that cannot be written: one warning line, False)."""
    leaves = [np.asarray(leaf) for leaf in jax.device_get(jax.tree_util.tree_leaves(args))]
    buffer = io.BytesIO()
    np.savez(
        buffer,
        exported=np.frombuffer(exported.serialize(), dtype=np.uint8),
        answer=np.frombuffer(answer, dtype=np.uint8),
        **{f"arg{i}": leaf for i, leaf in enumerate(leaves)},
    )
    return write_entry(path, buffer.getvalue())


def loaded(path: Path, signature: tuple, like: tuple):
    """The jitted call of the entry at ``path`` for ``signature`` (its arguments' tree and
    leaves, as :func:`jaxvib.evaluate.programs._signature` gives them); None where there is
    no entry or it fails its check (one warning line naming it). The check's arguments are
    placed as those of the call ``like`` are (so it compiles what that call needs anyway)."""
    payload = read_entry(path)
    if payload is None:
        return None
    try:
        exported, args, answer = _unpacked(payload, signature)
        _initialize_lapack()
        call = jax.jit(exported.call)
        got = known_answer(call(*jax.tree_util.tree_map(_placed_as, args, like)))
    except Exception as exc:  # noqa: BLE001 - an entry that does not load or run is replaced
        why = f"does not load or run ({type(exc).__name__})"
    else:
        if got == answer:
            return call
        why = "its known answer differs (a wrong program or compiled executable)"
    warn_once(("program", str(path)), f"compile cache program {path}: {why}; tracing it again")
    return None


def _unpacked(payload: bytes, signature: tuple) -> tuple:
    """(module, the creating call's arguments as a tree of ``signature``'s, known answer)."""
    tree, *leaves = signature
    with np.load(io.BytesIO(payload), allow_pickle=False) as z:
        exported = export.deserialize(bytearray(z["exported"].tobytes()))
        answer = z["answer"].tobytes()
        stored = [z[f"arg{i}"] for i in range(len(z.files) - 2)]
    if len(stored) != len(leaves):
        raise ValueError(f"{len(stored)} stored arguments for {len(leaves)}")
    args = []
    for value, (shape, dtype, _) in zip(stored, leaves, strict=True):
        if isinstance(dtype, type) and not isinstance(dtype, np.dtype):  # a Python scalar
            value = dtype(value.item())
        elif value.shape != tuple(shape) or value.dtype != dtype:
            raise ValueError(f"a stored argument of {value.shape} {value.dtype}")
        args.append(value)
    return exported, jax.tree_util.tree_unflatten(tree, args), answer


def _placed_as(value: np.ndarray, like):
    """``value`` where the call's own argument ``like`` is: on its devices if it is a
    committed array, else left to the call (a host array, an uncommitted one)."""
    if isinstance(like, jax.Array) and like.committed:
        return jax.device_put(value, like.sharding)
    return value


@lru_cache(maxsize=1)
def _initialize_lapack() -> None:
    """Load jaxlib's LAPACK kernels: jaxlib fills their function pointers when it lowers a
    LAPACK call, so a deserialized program run in a process that lowered none would call a
    null pointer (jax-ml/jax#29610). Lowering one float64 eigh loads them all."""
    jax.jit(jnp.linalg.eigh).lower(np.eye(2))
