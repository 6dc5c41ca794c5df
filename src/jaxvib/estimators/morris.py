"""Morris screening: elementary effects along one-at-a-time trajectories (Morris 1991), with
mu, mu* (Campolongo, Cariboni and Saltelli 2007) and sigma, compared with the exact gradients.

Design (Morris 1991; Saltelli et al. 2004, ch. 3): a p-level grid {0, 1/(p-1), ..., 1} of the
unit cube and the step Delta = p / (2 (p - 1)); each of the r trajectories starts at a random
base point x* (coordinates on {0, ..., 1 - Delta}) and moves each input once, in a random order,
by +Delta or -Delta: d + 1 points, B* = (J x* + Delta/2 ((2B - J) D* + J)) P*.

Inputs (``mapping``): the unit coordinate u is the input's quantile q, x = F^-1(q).
- ``grid`` (the default; Morris 1991, Saltelli et al. 2004 and SALib's ``morris.sample``):
  q = u, the levels {0, 1/(p-1), ..., 1} at the input's bounds and the step Delta of the
  quantile (of the range for a uniform input); defined for bounded inputs only.
- ``centred-quantile``: q = (u (p - 1) + 1/2) / p, the centre of each level's
  equal-probability interval (q in {1/(2p), ..., 1 - 1/(2p)}), so every point is finite for
  unbounded inputs too; a step then moves q by Delta (p - 1) / p (p = 4: half the range, never
  to a bound), so mu* and sigma are smaller than the standard grid's (ranking aside, they are
  not comparable with a standard Morris run).

Elementary effect of input i in a trajectory: EE_i = (f(after) - f(before)) / (u_i(after) -
u_i(before)), in units of f per unit of u (SALib's convention, so mu, mu* and sigma equal
SALib's on the same trajectories); mu_i = mean EE_i, mu*_i = mean |EE_i|, sigma_i = sd(EE_i)
(ddof 1). The interval of mu* is a percentile bootstrap over the trajectories.

Gradient counterpart: as Delta -> 0, EE_i -> df/du_i = df/dx_i dx/dq dq/du =
grad_i (dq/du) / f_i(x_i) (dq/du = 1 on the grid, (p - 1) / p centred), so
mu*_i -> E|df/du_i| and a DGSM in u, nu_i = E[(df/du_i)^2];
:func:`gradient_agreement` compares them at the trajectory points. Where the MLRF jumps
between modes inside a step, EE sees the jump and the gradient does not.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from jaxvib.estimators.tables import estimate, per_input_frame

DEFAULT_LEVELS = 4
DEFAULT_BOOT = 1000
DEFAULT_CONFIDENCE = 0.95
MAPPINGS = ("grid", "centred-quantile")
DEFAULT_MAPPING = "grid"


def step(levels: int) -> float:
    """Delta = p / (2 (p - 1)) of a p-level grid (p even gives equal-probability steps)."""
    return levels / (2.0 * (levels - 1.0))


def morris_trajectories(d: int, r: int, *, levels: int = DEFAULT_LEVELS, seed: int = 0):
    """r trajectories of d + 1 points on the p-level unit grid, shape (r, d + 1, d)."""
    for label, value, low in (("d", d, 1), ("r", r, 2), ("levels", levels, 2)):
        if int(value) != value or value < low:
            raise ValueError(f"{label} must be an integer >= {low}; got {value!r}")
    if levels % 2:
        raise ValueError(f"levels must be even (equal-probability steps); got {levels}")
    delta = step(levels)
    rng = np.random.default_rng(seed)
    b = np.tril(np.ones((d + 1, d)), k=-1)
    j = np.ones((d + 1, d))
    starts = np.arange(levels // 2) / (levels - 1)  # {0, ..., 1 - Delta}
    out = np.empty((r, d + 1, d))
    for t in range(r):
        x0 = rng.choice(starts, size=d)
        signs = np.diag(rng.choice([-1.0, 1.0], size=d))
        perm = np.eye(d)[rng.permutation(d)]
        out[t] = (j * x0 + 0.5 * delta * ((2.0 * b - j) @ signs + j)) @ perm
    return out


def check_mapping(mapping: str) -> str:
    if mapping not in MAPPINGS:
        raise ValueError(f"mapping must be one of {', '.join(MAPPINGS)}; got {mapping!r}")
    return mapping


def quantile_slope(levels: int, mapping: str = DEFAULT_MAPPING) -> float:
    """dq/du of :func:`unit_to_quantile`: 1 on the grid, (p - 1) / p centred."""
    return 1.0 if check_mapping(mapping) == "grid" else (levels - 1) / levels


def unit_to_quantile(u: np.ndarray, levels: int, mapping: str = DEFAULT_MAPPING) -> np.ndarray:
    """The quantile q of each unit grid coordinate: u itself on the standard grid, or
    (u (p - 1) + 1/2) / p centred (module doc)."""
    u = np.asarray(u, dtype=np.float64)
    if check_mapping(mapping) == "grid":
        return u
    return (u * (levels - 1) + 0.5) / levels


def _steps(traj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(input moved, signed unit step) of each of the d steps of each trajectory, (r, d)."""
    diff = np.diff(traj, axis=1)  # (r, d, d)
    moved = np.argmax(np.abs(diff), axis=2)
    du = np.take_along_axis(diff, moved[..., None], axis=2)[..., 0]
    return moved, du


@dataclass(frozen=True)
class MorrisResult:
    """mu, mu* (with its interval) and sigma of d inputs, arrays (d,)."""

    names: tuple[str, ...]
    mu: np.ndarray
    mu_star: np.ndarray
    mu_star_ci: np.ndarray  # (d, 2)
    sigma: np.ndarray
    effects: np.ndarray  # (r, d) elementary effects of the trajectories used
    n_trajectories: int
    n_dropped: int
    levels: int
    delta: float
    n_boot: int
    confidence: float

    def to_frame(self):
        """One row per input: mu, mu* with its interval, sigma."""
        mu_star = estimate("mu_star", self.mu_star, self.mu_star_ci)
        return per_input_frame(self.names, {"mu": self.mu, **mu_star, "sigma": self.sigma})


def elementary_effects(traj: np.ndarray, y: np.ndarray) -> np.ndarray:
    """EE (r, d) of input i in each trajectory from its points (r, d + 1, d) and outputs
    (r, d + 1)."""
    traj = np.asarray(traj, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    r, k, d = traj.shape
    if k != d + 1 or y.shape != (r, k):
        raise ValueError(
            f"need trajectories (r, d + 1, d) and outputs (r, d + 1); got "
            f"{traj.shape} and {y.shape}"
        )
    moved, du = _steps(traj)
    ee = np.empty((r, d))
    np.put_along_axis(ee, moved, np.diff(y, axis=1) / du, axis=1)
    return ee


def morris_indices(
    traj: np.ndarray,
    y: np.ndarray,
    *,
    levels: int = DEFAULT_LEVELS,
    names: Sequence[str] | None = None,
    n_boot: int = DEFAULT_BOOT,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> MorrisResult:
    """mu, mu*, sigma from trajectories (r, d + 1, d) and outputs (r, d + 1); a trajectory
    with a non-finite output (a failed design) is dropped whole and counted."""
    traj = np.asarray(traj, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    d = traj.shape[-1]
    names = tuple(names) if names is not None else tuple(f"x{i + 1}" for i in range(d))
    if len(names) != d:
        raise ValueError(f"{len(names)} names for {d} inputs")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    if n_boot < 2:
        raise ValueError(f"n_boot must be >= 2; got {n_boot}")
    ee = elementary_effects(traj, y)
    keep = np.all(np.isfinite(ee), axis=1)
    ee = ee[keep]
    r = ee.shape[0]
    if r < 2:
        raise ValueError(f"need at least 2 trajectories without a failed design; got {r}")
    rng = np.random.default_rng(seed)
    boot = np.abs(ee)[rng.integers(0, r, size=(n_boot, r))].mean(axis=1)  # (n_boot, d)
    tail = 50.0 * (1.0 - confidence)
    return MorrisResult(
        names=names,
        mu=ee.mean(axis=0),
        mu_star=np.abs(ee).mean(axis=0),
        mu_star_ci=np.percentile(boot, [tail, 100.0 - tail], axis=0).T,
        sigma=ee.std(axis=0, ddof=1),
        effects=ee,
        n_trajectories=r,
        n_dropped=int(np.count_nonzero(~keep)),
        levels=int(levels),
        delta=step(levels),
        n_boot=int(n_boot),
        confidence=float(confidence),
    )


@dataclass(frozen=True)
class GradientAgreement:
    """mu* against its exact-gradient limit E|df/du_i| and the DGSM nu_i = E[(df/du_i)^2]
    at the same (usable) trajectory points; arrays (d,)."""

    names: tuple[str, ...]
    mu_star: np.ndarray
    gradient_mu_star: np.ndarray
    gradient_mu_star_se: np.ndarray
    dgsm_nu_u: np.ndarray
    ratio: np.ndarray  # mu* / E|df/du|
    spearman_mu_star_dgsm: float  # rank correlation of mu* with sqrt(nu_u) over the inputs
    same_top: bool  # the same input ranks first by both
    n_points: int

    def to_frame(self):
        """One row per input: mu* beside the gradients' mean |df/du| and the DGSM."""
        return per_input_frame(
            self.names,
            {
                "mu_star": self.mu_star,
                "gradient_mu_star": self.gradient_mu_star,
                "gradient_mu_star_se": self.gradient_mu_star_se,
                "dgsm_nu_u": self.dgsm_nu_u,
                "ratio": self.ratio,
            },
        )


def gradient_agreement(morris: MorrisResult, grad_u: np.ndarray) -> GradientAgreement:
    """Compare ``morris`` with the gradients df/du (n, d) at its trajectory points (rows with
    a non-finite entry dropped)."""
    g = np.asarray(grad_u, dtype=np.float64)
    g = g[np.all(np.isfinite(g), axis=1)]
    if g.shape[0] < 2:
        raise ValueError(f"need at least 2 finite gradient rows; got {g.shape[0]}")
    abs_g = np.abs(g)
    gm = abs_g.mean(axis=0)
    nu = (g * g).mean(axis=0)
    rho = float(stats.spearmanr(morris.mu_star, np.sqrt(nu)).statistic)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = morris.mu_star / gm
    return GradientAgreement(
        names=morris.names,
        mu_star=morris.mu_star,
        gradient_mu_star=gm,
        gradient_mu_star_se=abs_g.std(axis=0, ddof=1) / np.sqrt(g.shape[0]),
        dgsm_nu_u=nu,
        ratio=ratio,
        spearman_mu_star_dgsm=rho,
        same_top=bool(np.argmax(morris.mu_star) == np.argmax(nu)),
        n_points=int(g.shape[0]),
    )
