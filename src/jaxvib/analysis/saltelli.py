"""A Saltelli design drawn from jaxvib's one sample source and grown by doubling: the part of
a Sobol study that samples and evaluates (the estimators of the indices are
:mod:`jaxvib.estimators.sobol`, functions of the outputs alone)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from jaxvib.estimators.sobol import (
    DEFAULT_BOOTSTRAP,
    DEFAULT_CONFIDENCE,
    SobolResult,
    ba_design,
    saltelli_design,
    sobol_indices,
    split_outputs,
    split_outputs_second_order,
    stack_design,
)
from jaxvib.sampling import unit_samples


def saltelli_unit(
    n_dims: int, start: int, stop: int, *, seed: int, sequence: str = "sobol"
) -> np.ndarray:
    """Base points ``start..stop-1`` of the 2d-dimensional unit sample, shape (stop-start, 2d).

    The points come from :func:`jaxvib.sampling.unit_samples`, the one source of unit-cube
    points: ``sequence="sobol"`` is its scrambled Sobol design, ``sequence="random"`` its
    counter-keyed Monte-Carlo design (``"mc"``). Point k is a function of (seed, k) alone, so
    a design can grow without re-evaluating the points it already has (keep N a power of 2
    for the Sobol sequence's balance).
    """
    if not 0 <= start <= stop:
        raise ValueError(f"need 0 <= start <= stop; got start={start}, stop={stop}")
    designs = {"sobol": "sobol", "random": "mc"}
    if sequence not in designs:
        raise ValueError(f"sequence must be 'sobol' or 'random'; got {sequence!r}")
    width = 2 * int(n_dims)
    return unit_samples(designs[sequence], width, int(seed), start, stop, stop)


@dataclass(frozen=True)
class AdaptiveSobol:
    """The last Sobol result of a grown design, every doubling's result and the design itself.

    ``a``, ``b`` (N, d), ``ab`` (d, N, d) and, with second order, ``ba`` (d, N, d) are the
    points of all N base rows in input units; ``fa``, ``fb`` (N,), ``fab`` and ``fba`` (N, d)
    their outputs (NaN for a failed design), for callers that need them (gradients at A,
    storage).
    """

    result: SobolResult
    steps: tuple[SobolResult, ...]  # the result at every doubling (the convergence history)
    converged: bool  # every half-width below the target (True when there was none)
    a: np.ndarray
    b: np.ndarray
    ab: np.ndarray
    fa: np.ndarray
    fb: np.ndarray
    fab: np.ndarray
    ba: np.ndarray | None = None
    fba: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Base rows evaluated (N)."""
        return int(self.fa.size)


def adaptive_sobol(
    evaluate: Callable[[np.ndarray], np.ndarray],
    ppfs: Sequence[Callable[[np.ndarray], np.ndarray]],
    *,
    names: Sequence[str] | None = None,
    n_start: int,
    target_halfwidth: float | None,
    max_n: int,
    seed: int,
    sequence: str = "sobol",
    n_boot: int = DEFAULT_BOOTSTRAP,
    confidence: float = DEFAULT_CONFIDENCE,
    on_step: Callable[[SobolResult], None] | None = None,
    second_order: bool = False,
) -> AdaptiveSobol:
    """Sobol indices, doubling N until every CI half-width < ``target_halfwidth`` or N = max_n.

    ``evaluate(x)`` maps points (m, d) in input units to outputs (m,) (NaN for a failed
    design); it only ever sees the NEW base rows of each doubling, so no point is evaluated
    twice. ``target_halfwidth=None`` runs N = ``n_start`` once. ``second_order`` adds the BA_i
    matrices (N (2d + 2) evaluations, the points ordered as `stack_design` with ``ba``) and
    S2.
    """
    d = len(ppfs)
    if n_start < 2 or max_n < n_start:
        raise ValueError(f"need 2 <= n_start <= max_n; got n_start={n_start}, max_n={max_n}")
    keys = ("a", "b", "ab", "fa", "fb", "fab") + (("ba", "fba") if second_order else ())
    parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    steps: list[SobolResult] = []
    have, want = 0, int(n_start)
    while True:
        unit = saltelli_unit(d, have, want, seed=seed, sequence=sequence)
        new = dict(zip(("a", "b", "ab"), saltelli_design(unit, ppfs), strict=True))
        if second_order:
            new["ba"] = ba_design(new["a"], new["b"])
        y = np.asarray(
            evaluate(stack_design(new["a"], new["b"], new["ab"], new.get("ba"))), dtype=np.float64
        )
        if second_order:
            outs = split_outputs_second_order(y, want - have, d)
        else:
            outs = split_outputs(y, want - have, d)
        new.update(zip(("fa", "fb", "fab", "fba"), outs, strict=False))
        for key in keys:
            parts[key].append(new[key])
        have = want
        result = sobol_indices(
            np.concatenate(parts["fa"]),
            np.concatenate(parts["fb"]),
            np.concatenate(parts["fab"]),
            np.concatenate(parts["fba"]) if second_order else None,
            names=names,
            n_boot=n_boot,
            confidence=confidence,
            seed=seed,
        )
        steps.append(result)
        if on_step is not None:
            on_step(result)
        if target_halfwidth is None or result.max_halfwidth < target_halfwidth or have >= max_n:
            break
        want = min(2 * have, int(max_n))
    data = {k: np.concatenate(v, axis=1 if k in ("ab", "ba") else 0) for k, v in parts.items()}
    return AdaptiveSobol(
        result=result,
        steps=tuple(steps),
        converged=target_halfwidth is None or result.max_halfwidth < target_halfwidth,
        **data,
    )
