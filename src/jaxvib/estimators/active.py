"""The active subspace of a function from its gradients (Constantine 2015, "Active Subspaces",
SIAM): C = E[grad f grad f^T] estimated by the sample mean of gradients in normalised inputs,
its eigenpairs by ``numpy.linalg.eigh``, and their uncertainty by a row bootstrap (section
3.3): percentile intervals of each eigenvalue, of each weight of the first eigenvector (each
replicate's sign aligned with the full-sample vector), and of the subspace distance
||W_k W_k^T - W_k^b W_k^b^T||_2 for each dimension k. The first direction is signed so that
its largest weight is positive. Pure numpy: the caller normalises the inputs and chooses the
rows (a run's: :mod:`jaxvib.analysis.active`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaxvib.estimators.tables import estimate, per_input_frame

DEFAULT_BOOT = 500


@dataclass(frozen=True)
class ActiveSubspace:
    """Eigen-decomposition of C (descending), bootstrap intervals and the summary data."""

    names: tuple[str, ...]
    scaling: tuple[str, ...]  # per input: "[-1, 1]", "sd" or "nataf u"
    eigenvalues: np.ndarray  # (d,)
    eigenvalue_ci: np.ndarray  # (d, 2)
    eigenvectors: np.ndarray  # (d, d), column k is w_{k+1}
    w1_ci: np.ndarray  # (d, 2)
    subspace_distance: np.ndarray  # (d - 1,) bootstrap mean for k = 1..d-1
    subspace_distance_ci: np.ndarray  # (d - 1, 2)
    summary_coordinate: np.ndarray  # (n,) w1^T x_n of each usable row
    mlrf_hz: np.ndarray  # (n,)
    n_boot: int
    confidence: float

    @property
    def w1(self) -> np.ndarray:
        return self.eigenvectors[:, 0]

    def to_frame(self):
        """One row per input: its weight in w1 with the interval, and the scaling used."""
        columns = {**estimate("w1", self.w1, self.w1_ci), "scaling": list(self.scaling)}
        return per_input_frame(self.names, columns, index=True)


def active_subspace(
    x_n: np.ndarray,
    grad_n: np.ndarray,
    mlrf: np.ndarray,
    *,
    names,
    scaling,
    n_boot: int = DEFAULT_BOOT,
    confidence: float = 0.95,
    seed: int = 0,
) -> ActiveSubspace:
    """Active subspace from normalised inputs x_n (n, d) and gradients grad_n (n, d)."""
    g = np.asarray(grad_n, dtype=np.float64)
    n, d = g.shape
    if n < 2:
        raise ValueError(f"need at least 2 usable rows for an active subspace; got {n}")
    lam, w = _eig(g.T @ g / n)
    w = w * np.where(w[np.argmax(np.abs(w), axis=0), np.arange(d)] < 0, -1.0, 1.0)
    rng = np.random.default_rng(seed)
    lam_b = np.empty((n_boot, d))
    w1_b = np.empty((n_boot, d))
    dist_b = np.empty((n_boot, max(d - 1, 0)))
    for b in range(n_boot):
        gb = g[rng.integers(0, n, n)]
        lb, wb = _eig(gb.T @ gb / n)
        lam_b[b] = lb
        w1_b[b] = wb[:, 0] * (1.0 if wb[:, 0] @ w[:, 0] >= 0 else -1.0)
        for k in range(1, d):
            diff = w[:, :k] @ w[:, :k].T - wb[:, :k] @ wb[:, :k].T
            dist_b[b, k - 1] = np.linalg.norm(diff, 2)
    q = [50 * (1 - confidence), 50 * (1 + confidence)]
    pct = (
        (lambda a: np.percentile(a, q, axis=0).T)
        if n_boot
        else (lambda a: np.full((a.shape[1], 2), np.nan))
    )
    return ActiveSubspace(
        names=tuple(names),
        scaling=tuple(scaling),
        eigenvalues=lam,
        eigenvalue_ci=pct(lam_b),
        eigenvectors=w,
        w1_ci=pct(w1_b),
        subspace_distance=dist_b.mean(axis=0) if n_boot else np.full(d - 1, np.nan),
        subspace_distance_ci=pct(dist_b),
        summary_coordinate=np.asarray(x_n, dtype=np.float64) @ w[:, 0],
        mlrf_hz=np.asarray(mlrf, dtype=np.float64),
        n_boot=n_boot,
        confidence=confidence,
    )


def _eig(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lam, w = np.linalg.eigh(0.5 * (c + c.T))
    order = np.argsort(lam)[::-1]
    return np.clip(lam[order], 0.0, None), w[:, order]
