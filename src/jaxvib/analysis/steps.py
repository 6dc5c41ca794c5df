"""How an analysis reports progress without printing: an optional callback
``progress(phase, done, total)`` (the CLI passes :class:`jaxvib.cli.progress.Progress`), and
a batch evaluated in steps so that the callback hears of it while it runs.

A phase named ``compiling ...`` is compilation (the CLI keeps it out of rates and ETAs): the
first step of a batch evaluator's first call compiles it, so that step is reported as
``compiling`` and the rest as ``evaluating``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

ProgressCallback = Callable[[str, int, "int | None"], None]

STEPS = 20  # a batch is cut into about this many steps (each a multiple of the compiled size)


def report(progress: ProgressCallback | None, phase: str, done: int = 0, total=None) -> None:
    """Call ``progress`` when there is one."""
    if progress is not None:
        progress(phase, int(done), None if total is None else int(total))


def evaluate_in_steps(
    evaluator,
    inputs: Mapping[str, np.ndarray],
    *,
    progress: ProgressCallback | None = None,
    phase: str = "evaluating",
    per_unit: int = 1,
):
    """``evaluator(inputs)`` (a :class:`jaxvib.evaluate.BatchEvaluator`), reporting
    ``progress(phase, done, total)`` after each step; the same rows as one call.

    Each step is a whole number of the evaluator's compiled pieces, so every piece (and so
    every row) is what one call computes; the next step is dispatched before the previous one
    is fetched, so the devices do not wait. ``done`` and ``total`` count designs, or units of
    ``per_unit`` consecutive designs (a Morris trajectory of d + 1 points).
    """
    n = len(next(iter(inputs.values()))) if inputs else 0
    batch = int(getattr(evaluator, "batch", 0) or 0)
    if progress is None or not batch or n <= batch or not hasattr(evaluator, "submit"):
        report(progress, f"compiling and {phase}", 0, n // per_unit)
        out = evaluator(inputs)
        report(progress, phase, n // per_unit, n // per_unit)
        return out
    size = batch * max(1, -(-n // (batch * STEPS)))
    bounds = [(lo, min(lo + size, n)) for lo in range(0, n, size)]
    report(progress, "compiling and evaluating the first step", 0, n // per_unit)
    pieces, pending = [], evaluator.submit(_slice(inputs, *bounds[0]))
    for k, (_, hi) in enumerate(bounds):
        following = None
        if k + 1 < len(bounds):
            following = evaluator.submit(_slice(inputs, *bounds[k + 1]))
        pieces.append(evaluator.finish(pending))
        report(progress, phase, hi // per_unit, n // per_unit)
        pending = following
    return concat_rows(pieces)


def _slice(inputs: Mapping[str, np.ndarray], lo: int, hi: int) -> dict:
    return {name: np.asarray(values)[lo:hi] for name, values in inputs.items()}


def concat_rows(pieces: list):
    """One :class:`~jaxvib.evaluate.EvaluatedRows` of ``pieces`` in order (no modes)."""
    if len(pieces) == 1:
        return pieces[0]
    rows = type(pieces[0])
    columns = {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}
    if pieces[0].gradient is None:
        return rows(columns)
    gradient = np.concatenate([p.gradient for p in pieces])
    return rows(columns, gradient, pieces[0].gradient_names)
