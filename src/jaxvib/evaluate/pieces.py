"""A batch evaluated in fixed-size pieces: padding, asynchronous dispatch, collection.

Every compiled batch function is called on pieces of one fixed length (the last one padded by
repeating its first row, a valid design), so a call never recompiles for a new length; all
pieces are dispatched before the first is fetched, so the devices never wait for the host.
"""

from __future__ import annotations

import jax
import numpy as np

from jaxvib.evaluate.devices import fetch
from jaxvib.status import Status


def dispatch(fn, x: dict, p, batch: int, extra=None) -> list:
    """Start ``fn(piece, p[, extra piece])`` on every padded piece of ``x``; :func:`collect`
    fetches them. ``fn`` is a :class:`~jaxvib.evaluate.devices.Mapped`."""
    n = len(next(iter(x.values()))) if x else 1
    if not x:
        x = {}
    p = fn.shared(p)
    pending = []
    for lo in range(0, n, batch):
        size = min(batch, n - lo)
        piece = padded({k: v[lo : lo + size] for k, v in x.items()}, batch)
        args = (piece, p)
        if extra is not None:
            args += (padded({"f": extra[lo : lo + size]}, batch)["f"],)
        pending.append((fn(*args), size))
    return pending


def run(fn, x: dict, p, batch: int, extra=None) -> dict:
    """``fn`` over ``x`` in padded pieces of ``batch`` (:func:`dispatch`, then :func:`collect`)."""
    return collect(dispatch(fn, x, p, batch, extra))


def collect(pending: list) -> dict:
    """Fetch dispatched pieces, trim their padding and join them; only the AMBIGUOUS rows
    keep their ``track_scores`` (the rest never read them, and they are the largest output:
    a reference-cluster x mode matrix per design)."""
    pieces = []
    for out, size in pending:
        out = trim(fetch(out), size)
        if isinstance(out, dict) and "track_scores" in out:
            out["track_scores"] = out["track_scores"][out["status"] == Status.AMBIGUOUS]
        pieces.append(out)
    return concat(pieces)


def padded(x: dict, size: int) -> dict:
    """Pad each (m,) array to (size,) by repeating its first value (a valid design)."""
    out = {}
    for k, v in x.items():
        if len(v) < size:
            v = np.concatenate([v, np.full(size - len(v), v[0])])
        out[k] = v
    return out


def trim(tree, size: int):
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[:size], tree)


def concat(pieces: list):
    if len(pieces) == 1:
        return pieces[0]
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *pieces)
