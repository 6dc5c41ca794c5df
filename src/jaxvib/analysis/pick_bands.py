"""Where the picked MLRF mode changes along a straight line through a study's box, and the
band of ``mixed`` designs around each change.

The property a ``compliance`` rule's confidence is built for (docs/mlrf.md): along any path
the pick changes only where the two largest parts of the compliance tie, and the row there
is ``mixed``; with a lead threshold above 1 the mixed rows around the change form a band of
positive width. This module finds the changes (a grid along the line, then bisection) and
measures the band (bisection to the nearest ``ok`` design on each side), for the tests and
for ``experiments/mlrf/``.

A *change* is a pair of designs closer than the bisection's resolution whose picked
frequencies differ by more than :data:`JUMP_RTOL` (relative): a change of index inside a
repeated eigenvalue (``modal.CLUSTER_RTOL``) moves the MLRF by nothing and is no jump.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaxvib.status import Status
from jaxvib.study import Study

JUMP_RTOL = 1e-5  # ten times modal.CLUSTER_RTOL: above any split inside a repeated eigenvalue
BISECTIONS = 40  # halvings of a grid step to a change: 2^-40 of it, far below any band
EDGE_BISECTIONS = 20  # halvings to a band's edge: its width to 1e-6 of a grid step


def study_box(study: Study) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of every varied input: its support, or its 0.1 % and 99.9 % quantiles
    where the support is unbounded (normal, lognormal: a lognormal's support starts at 0)."""
    low, high = [], []
    for v in study.varied:
        a, b = v.support()
        if not np.isfinite(b) or not np.isfinite(a):
            a, b = (float(q) for q in v.ppf(np.array([1e-3, 1.0 - 1e-3])))
        low.append(a)
        high.append(b)
    return np.asarray(low), np.asarray(high)


def chord(z0: np.ndarray, direction: np.ndarray) -> tuple[float, float]:
    """The range of t for which z0 + t direction stays in the unit cube (z0 inside it)."""
    with np.errstate(divide="ignore"):
        to_low, to_high = -z0 / direction, (1.0 - z0) / direction
    lo = np.where(direction != 0, np.minimum(to_low, to_high), -np.inf)
    hi = np.where(direction != 0, np.maximum(to_low, to_high), np.inf)
    return float(lo.max()), float(hi.min())


@dataclass(frozen=True)
class Line:
    """A straight line through a study's box, in its unit-cube coordinates."""

    study: Study
    low: np.ndarray
    high: np.ndarray
    z0: np.ndarray
    direction: np.ndarray
    t_range: tuple[float, float]

    def inputs(self, t) -> dict[str, np.ndarray]:
        z = self.z0[None, :] + np.asarray(t, dtype=float)[:, None] * self.direction[None, :]
        x = self.low + np.clip(z, 0.0, 1.0) * (self.high - self.low)
        return {name: x[:, i] for i, name in enumerate(self.study.varied_names)}


def random_line(study: Study, rng: np.random.Generator) -> Line:
    """The chord of the study's box through a uniform point in a uniform direction."""
    low, high = study_box(study)
    z0 = rng.uniform(size=low.size)
    direction = rng.standard_normal(low.size)
    direction /= np.linalg.norm(direction)
    return Line(study, low, high, z0, direction, chord(z0, direction))


@dataclass(frozen=True)
class Change:
    """One change of the picked mode: the last design before it (``t_before``) and the first
    after it, their modes, frequencies and statuses, and the band of mixed rows around it."""

    t_before: float
    t_after: float
    modes: tuple[int, int]
    hz: tuple[float, float]
    statuses: tuple[int, int]
    band: tuple[float, float] = (np.nan, np.nan)  # distance to the nearest ok row each side


def _picks(evaluate, line: Line, t):
    out = evaluate(line.inputs(t))
    return np.asarray(out["mlrf_mode"]), np.asarray(out["mlrf_hz"]), np.asarray(out["status"])


def _jumps(mode_a, mode_b, hz_a, hz_b) -> np.ndarray:
    return (mode_a != mode_b) & (np.abs(hz_a - hz_b) > JUMP_RTOL * np.fmax(hz_a, hz_b))


def find_changes(evaluate, line: Line, n_grid: int = 129) -> list[Change]:
    """Every change of the picked mode between neighbouring points of an ``n_grid`` grid along
    the line, bisected to :data:`BISECTIONS` halvings of the grid step (one batch per
    halving for all changes). ``evaluate`` maps an input dict to evaluator rows."""
    t = np.linspace(*line.t_range, n_grid)
    mode, hz, _ = _picks(evaluate, line, t)
    at = np.flatnonzero(mode[:-1] != mode[1:])
    a, b = t[at], t[at + 1]
    ma, mb = mode[at], mode[at + 1]
    for _ in range(BISECTIONS):
        if not a.size:
            break
        mid = 0.5 * (a + b)
        mm, _, _ = _picks(evaluate, line, mid)
        left = mm == ma  # the change lies in (mid, b)
        a, ma = np.where(left, mid, a), np.where(left, mm, ma)
        b, mb = np.where(left, b, mid), np.where(left, mb, mm)
    if not a.size:
        return []
    mode_a, hz_a, st_a = _picks(evaluate, line, a)
    mode_b, hz_b, st_b = _picks(evaluate, line, b)
    jumps = _jumps(mode_a, mode_b, hz_a, hz_b)
    return [
        Change(float(a[i]), float(b[i]), (int(mode_a[i]), int(mode_b[i])),
               (float(hz_a[i]), float(hz_b[i])), (int(st_a[i]), int(st_b[i])))
        for i in np.flatnonzero(jumps)
    ]  # fmt: skip


def status_at(evaluate, line: Line, t) -> np.ndarray:
    """The statuses of the designs at ``t`` along the line."""
    return _picks(evaluate, line, np.atleast_1d(t))[2]


def band(evaluate, line: Line, change: Change, n_grid: int = 33) -> tuple[float, float]:
    """Distance (in t) from the change to the nearest ``ok`` design before and after it: the
    first ok grid point on each side, bisected back towards the change to the edge of the
    mixed rows (the line's end where none is ok)."""
    lo, hi = line.t_range
    edges = []
    for start, end in ((change.t_before, lo), (change.t_after, hi)):
        t = np.linspace(start, end, n_grid)
        ok = status_at(evaluate, line, t) == Status.OK
        if not ok.any():
            edges.append(abs(end - start))
            continue
        i = int(np.argmax(ok))
        inside, outside = t[max(i - 1, 0)], t[i]
        for _ in range(EDGE_BISECTIONS):
            mid = 0.5 * (inside + outside)
            if status_at(evaluate, line, mid)[0] == Status.OK:
                outside = mid
            else:
                inside = mid
        edges.append(abs(outside - start))
    return edges[0], edges[1]
