"""The failure regions a sample of failure points covers, and the shared parts of the sampled
rare-event results (:mod:`.subset`, :mod:`.nais`).

A region is a cluster of failure points in standard-normal space by direction: average-linkage
clustering (scipy.cluster.hierarchy) on the cosine distance between the points u / |u|, cut at
``REGION_COS_DISTANCE``. Points of one region share a direction (that of its design point)
spread by the d - 1 tangent coordinates; points of two regions at the angle theta apart have
mean cosine distance near 1 - cos(theta). Average linkage, unlike single linkage, does not
chain two regions together through the few points where they meet. Each region reports its
share of the failure probability (the weights of its points), its number of points and its
most probable sampled point (the one closest to the origin), a start for FORM.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REGION_COS_DISTANCE = 0.7  # cut: regions whose points are on average > ~72 degrees apart
MAX_CLUSTER_POINTS = 600  # average linkage is O(n^2) in memory: cluster at most these points
MIN_REGION_SHARE = 0.005  # a cluster with less of P is merged into the nearest region


@dataclass(frozen=True)
class Region:
    """One failure region: ``share`` of P, ``n`` sampled points, the sampled failure point
    closest to the origin ``u_min`` and its distance ``beta_min`` (>= the region's beta)."""

    share: float
    n: int
    u_min: np.ndarray
    beta_min: float

    def row(self) -> dict:
        return {"share": self.share, "n": self.n, "beta_min": self.beta_min}


def failure_regions(
    u: np.ndarray, weights: np.ndarray | None = None, *, seed: int = 0
) -> tuple[Region, ...]:
    """The regions of failure points ``u`` (n, d) with probability weights (default equal),
    largest share first. At most MAX_CLUSTER_POINTS are clustered (a seeded subsample); every
    point is then given the region of its nearest clustered point by direction."""
    from scipy.cluster.hierarchy import fcluster, linkage

    u = np.atleast_2d(np.asarray(u, dtype=np.float64))
    if len(u) == 0:
        return ()
    w = np.ones(len(u)) if weights is None else np.asarray(weights, dtype=np.float64)
    norm = np.linalg.norm(u, axis=1)
    unit = u / np.where(norm > 0, norm, 1.0)[:, None]
    if len(u) == 1:
        labels = np.zeros(1, dtype=int)
    else:
        rng = np.random.default_rng(seed)
        pick = (
            np.sort(rng.choice(len(u), MAX_CLUSTER_POINTS, replace=False))
            if len(u) > MAX_CLUSTER_POINTS
            else np.arange(len(u))
        )
        tree = linkage(unit[pick], method="average", metric="cosine")
        sub = fcluster(tree, t=REGION_COS_DISTANCE, criterion="distance") - 1
        labels = sub[np.argmax(unit @ unit[pick].T, axis=1)]
    labels = _merge_small(labels, unit, w)
    total = float(w.sum())
    regions = []
    for k in np.unique(labels):
        inside = labels == k
        j = np.flatnonzero(inside)[np.argmin(norm[inside])]
        regions.append(
            Region(
                share=float(w[inside].sum() / total) if total > 0 else float("nan"),
                n=int(inside.sum()),
                u_min=u[j].copy(),
                beta_min=float(norm[j]),
            )
        )
    return tuple(sorted(regions, key=lambda r: -r.share))


def _merge_small(labels: np.ndarray, unit: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Clusters holding < MIN_REGION_SHARE of the weight join the region nearest in direction:
    a handful of points where two regions meet is not a region of its own."""
    labels = labels.copy()
    total = w.sum()
    while True:
        keys = np.unique(labels)
        shares = np.array([w[labels == k].sum() for k in keys]) / total
        small = keys[shares < MIN_REGION_SHARE]
        if len(keys) == 1 or len(small) == 0:
            return labels
        k = small[np.argmin(shares[shares < MIN_REGION_SHARE])]
        big = [c for c in keys if c != k]
        centres = np.array([unit[labels == c].mean(axis=0) for c in big])
        mean = unit[labels == k].mean(axis=0)
        labels[labels == k] = big[int(np.argmax(centres @ mean))]


def regions_frame(regions) -> list[dict]:
    return [{"region": i, **r.row()} for i, r in enumerate(regions)]


def lognormal_ci(p: float, cov: float, confidence: float) -> tuple[float, float]:
    """P exp(-+ z delta): the interval of an estimate that is a product of level estimates
    (log P a sum, nearly normal), with delta its c.o.v.; keeps the lower end > 0."""
    from scipy import stats

    z = float(stats.norm.ppf(0.5 + confidence / 2.0))
    if not (p > 0 and np.isfinite(cov)):
        return (float("nan"), float("nan"))
    return (p * float(np.exp(-z * cov)), p * float(np.exp(z * cov)))


def values_of(limit_state):
    """A sampling method's g(u) -> (n,) from a FORM limit state (g, grad, ok): NaN where not
    ok (a failed solve), so the sampler can leave the point out and count it."""

    def g(u):
        val, _, ok = limit_state(u)
        return np.where(ok, np.asarray(val, dtype=np.float64), np.nan)

    return g
