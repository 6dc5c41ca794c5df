"""Derivatives of a repeated (clustered) eigenvalue, for one design.

At a c-fold eigenvalue lambda with M-orthonormal eigenvector basis X_c (n x c) the eigenvalues
are not differentiable, but along a direction e_i each branch has a one-sided derivative: the
eigenvalues mu of the c x c matrix X_c^T (dK/dp_i - lambda dM/dp_i) X_c (Sun 1990;
Seyranian, Lund and Olhoff 1994). They do not depend on which basis of the eigenspace LAPACK
returned. Along +e_i the branches leave the cluster in ascending order of mu, with the
limiting eigenvectors X_c V (V the eigenvectors of that c x c matrix); along -e_i in
descending order. Which branch is the MLRF on each side is decided by the MLRF rule applied
to those limiting modes (``pick``), so ``right``/``left`` are the one-sided derivatives of the
MLRF itself, whatever the rule. The trace over the cluster (the derivative of the cluster
mean) is smooth. In Hz: df = dlambda / (8 pi^2 f).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from jaxvib.core.modal import roundoff_tolerance


@dataclass(frozen=True)
class ClusterDerivatives:
    """The selected mode's cluster and its mathematically defined derivatives (Hz per SI).

    ``size`` modes (0-based ``members``); ``gap`` the selected mode's relative frequency gap
    to its nearest neighbour (inside the cluster); ``separation`` the cluster's relative gap to
    the nearest mode outside it; ``rank`` the selected mode's position in the cluster;
    ``directional_derivatives[p]`` the ``size`` branch slopes along +p, ascending;
    ``right``/``left`` the selected branch's one-sided derivatives d f / d p for p increasing /
    decreasing; ``mean_gradient[p]`` the derivative of the cluster's mean frequency (smooth).
    ``roundoff[p]`` is the round-off of those derivatives along p: a value at or below it is
    given as an exact 0.
    """

    size: int
    members: tuple[int, ...]
    gap: float
    separation: float
    rank: int
    directional_derivatives: dict[str, tuple[float, ...]]
    right: dict[str, float]
    left: dict[str, float]
    mean_gradient: dict[str, float]
    roundoff: dict[str, float]


def cluster_derivatives(
    frequencies_hz: np.ndarray,
    eigenvalues: np.ndarray,
    shapes: np.ndarray,
    members: np.ndarray,
    selected: int,
    dmass: Mapping[str, np.ndarray],
    dstiffness: Mapping[str, np.ndarray],
    pick: Callable[[np.ndarray], int],
) -> ClusterDerivatives:
    """:class:`ClusterDerivatives` of the cluster ``members`` (bool (n,)) holding mode
    ``selected``; ``shapes`` M-normalised (n_dof, n); ``dmass``/``dstiffness`` {p: dM/dp};
    ``pick(shapes) -> index`` applies the MLRF rule to a full set of mode shapes."""
    idx = np.flatnonzero(members)
    x = np.asarray(shapes)[:, idx]
    lam = float(np.mean(np.asarray(eigenvalues)[idx]))
    f = np.sqrt(lam) / (2 * np.pi)
    to_hz = 1.0 / (8 * np.pi**2 * f)
    rank = int(np.searchsorted(idx, selected))
    c = idx.size
    # A slope is x_i^T (dK - lambda dM) x_j with eigenvectors accurate to about
    # roundoff_tolerance * ||X||: below that bound it is the rounding of eigenvector entries
    # that vanish in exact arithmetic (the DOFs p does not reach), and it is given as 0.
    scale = roundoff_tolerance(x.shape[0]) * np.linalg.norm(x, 2) ** 2 * to_hz
    directional, right, left, mean, roundoff = {}, {}, {}, {}, {}
    for name in dstiffness:
        dk, dm = np.asarray(dstiffness[name]), np.asarray(dmass[name])
        bound = float(scale * (np.linalg.norm(dk, 2) + lam * np.linalg.norm(dm, 2)))
        d = x.T @ (dk - lam * dm) @ x
        mu, v = np.linalg.eigh(0.5 * (d + d.T))
        mu = _zero_below(mu * to_hz, bound)  # monotone: the slopes stay ascending
        directional[name] = tuple(float(m) for m in mu)
        right[name] = _side(pick, shapes, idx, x @ v, mu)
        left[name] = _side(pick, shapes, idx, (x @ v)[:, ::-1], mu[::-1])
        mean[name] = float(_zero_below(np.trace(d) / c * to_hz, bound))
        roundoff[name] = bound
    freqs = np.asarray(frequencies_hz)
    others = np.delete(freqs, idx)
    f_sel = freqs[selected]
    inside = np.delete(freqs[idx], rank)
    gap = float(np.min(np.abs(inside - f_sel)) / f_sel) if inside.size else np.inf
    sep = float(np.min(np.abs(others - f_sel)) / f_sel) if others.size else np.inf
    return ClusterDerivatives(c, tuple(int(i) for i in idx), gap, sep, rank, directional,
                              right, left, mean, roundoff)  # fmt: skip


def _zero_below(values, bound: float):
    """``values`` with every entry of magnitude <= ``bound`` an exact 0."""
    return np.where(np.abs(values) <= bound, 0.0, values)


def _side(pick, shapes, idx, limit, mu) -> float:
    """Slope of the branch the rule picks when the cluster's modes are ``limit`` (columns in
    the order the branches leave the cluster) with slopes ``mu``; NaN if it picks no member."""
    full = np.array(shapes, copy=True)
    full[:, idx] = limit
    j = int(pick(full))
    where = np.flatnonzero(idx == j)
    return float(mu[where[0]]) if where.size else float("nan")
