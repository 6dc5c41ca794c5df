"""P(MLRF < F) (or > F) of a study by Monte Carlo, FORM and importance sampling.

- Monte Carlo: iid points (the ``mc`` design of :mod:`jaxvib.sampling`, keyed by the study
  seed) through the study's input map; P with a Wilson interval over the ok rows.
- FORM: the design point in standard-normal space by iHL-RF
  (:func:`jaxvib.analysis.reliability_form.form_ihlrf`) on g(u) = s (MLRF(x(u)) - F),
  s = +1 for ``below`` and -1 for ``above``, with the evaluator's exact dMLRF/dx taken through
  the Nataf map (:mod:`jaxvib.analysis.reliability_transform`): correlated inputs (a Gaussian
  copula, ``study.correlation``) enter as z = L u. beta, P = Phi(-beta), alpha_i^2 (for
  correlated inputs the alpha refer to the independent u_j, j in the inputs' order).
- Importance sampling: N(u*, I), so FORM's error is measured, not assumed.

Every design evaluated is counted as one solver call. Failed designs (status not ok) enter
no estimate: MC and IS report how many were left out, FORM's line search steps back.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special

from jaxvib.analysis.reliability_form import (
    FormResult,
    ImportanceSampling,
    form_ihlrf,
    importance_sampling,
    inverse_form,
)
from jaxvib.analysis.reliability_transform import NatafTransform
from jaxvib.analysis.summary import wilson_interval
from jaxvib.jaxsetup import configure
from jaxvib.sampling import unit_samples

DIRECTIONS = ("below", "above")
TARGETS = (1e-1, 1e-2, 1e-4)
MIN_MC_HITS = 50  # a target P is set from an MC quantile only if n P >= this, else inverse FORM
DEFAULT_BATCH = 64  # evaluator batch: ~10 ms per call, so one FORM step costs one small call
IS_SEED_OFFSET = 0x15  # IS draws a stream apart from the study's own rows


@dataclass(frozen=True)
class MonteCarlo:
    threshold: float
    direction: str
    p: float
    ci: tuple[float, float]
    count: int
    n: int
    n_ok: int
    n_failed: int
    solver_calls: int
    confidence: float


@dataclass(frozen=True)
class ThresholdResult:
    """MC, FORM and IS at one threshold; ``target`` the P it was chosen for (or None)."""

    threshold: float
    direction: str
    target: float | None
    chosen_by: str  # "user", "mc-quantile" or "inverse-form"
    mc: MonteCarlo | None
    form: FormResult
    x_star: dict[str, float]
    importance: ImportanceSampling | None


@dataclass(frozen=True)
class ReliabilityResult:
    names: tuple[str, ...]
    rows: tuple[ThresholdResult, ...]
    mc_values: np.ndarray  # the ok MC MLRF values (Hz), for the exceedance curve
    n_mc: int
    n_is: int
    seed: int
    correlated: bool
    selection_calls: int  # solves spent choosing thresholds by inverse FORM
    solver_calls: int  # all solves of the analysis
    study_source: str
    study_hash: str
    model: str
    formulation: str
    rule: str


class ReliabilityProblem:
    """A study's MLRF as a function of standard-normal u, with the solves counted.

    One compiled :class:`jaxvib.evaluate.BatchEvaluator` (gradients on) serves MC, FORM and IS.
    """

    def __init__(self, study, *, batch_size: int = DEFAULT_BATCH, evaluator=None):
        if not study.gradients:
            study = study.replace(gradients=True)
        self.study = study
        self.transform = NatafTransform.from_study(study)
        self.names = self.transform.names
        if evaluator is None:
            from jaxvib.evaluate import BatchEvaluator

            evaluator = BatchEvaluator(study, batch_size=batch_size)
        self.evaluator = evaluator
        self.solver_calls = 0

    def mlrf_u(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(MLRF (n,) Hz, grad_u MLRF (n, d), ok (n,)) at standard-normal points u (n, d)."""
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        x = self.transform.x_of_u(u)
        out = self.evaluator({n: x[:, j] for j, n in enumerate(self.names)})
        self.solver_calls += len(u)
        mlrf = np.asarray(out["mlrf_hz"], dtype=np.float64)
        grad_x = np.column_stack([out[f"grad_{n}"] for n in self.names])
        ok = (np.asarray(out["status"]) == 0) & np.isfinite(mlrf)
        ok &= np.all(np.isfinite(grad_x), axis=1)
        return mlrf, self.transform.grad_u(u, grad_x), ok

    def limit_state(self, threshold: float, direction: str):
        """g(u) = s (MLRF - F): failure (g <= 0) is MLRF <= F for below, >= F for above."""
        s = _sign(direction)

        def g(u):
            mlrf, grad, ok = self.mlrf_u(u)
            return s * (mlrf - threshold), s * grad, ok

        return g

    def monte_carlo_values(self, n: int, seed: int) -> tuple[np.ndarray, int, int]:
        """(ok MLRF values, n, calls) of n iid points."""
        d = len(self.names)
        before = self.solver_calls
        values = []
        step = max(self.evaluator.batch if hasattr(self.evaluator, "batch") else 1024, 4096)
        for lo in range(0, n, step):
            hi = min(n, lo + step)
            u = special.ndtri(unit_samples("mc", d, seed, lo, hi, n))
            mlrf, _, ok = self.mlrf_u(u)
            values.append(mlrf[ok])
        return np.concatenate(values), n, self.solver_calls - before

    def form(self, threshold: float, direction: str, **options) -> tuple[FormResult, dict]:
        res = form_ihlrf(self.limit_state(threshold, direction), len(self.names), **options)
        x = self.transform.x_of_u(res.u_star[None, :])[0]
        return res, dict(zip(self.names, map(float, x), strict=True))

    def importance(self, threshold, direction, centre, n, seed, confidence=0.95):
        g = self.limit_state(threshold, direction)
        return importance_sampling(g, centre, n, seed=seed, confidence=confidence)

    def threshold_for(self, p: float, direction: str) -> tuple[float, int]:
        """The threshold at which FORM gives P = p (inverse FORM); (F, solver calls)."""
        s = _sign(direction)

        def h(u):
            mlrf, grad, ok = self.mlrf_u(u)
            return s * mlrf, s * grad, ok

        beta = float(-special.ndtri(p))
        _, value, calls = inverse_form(h, len(self.names), beta)
        return s * value, calls


def _sign(direction: str) -> float:
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be 'below' or 'above'; got {direction!r}")
    return 1.0 if direction == "below" else -1.0


def mc_estimate(values, n, calls, threshold, direction, confidence=0.95) -> MonteCarlo:
    """P(MLRF < F) (below) or P(MLRF > F) (above) from ok MC values, Wilson CI."""
    v = np.asarray(values, dtype=np.float64)
    k = int(np.count_nonzero(v < threshold if direction == "below" else v > threshold))
    lo, hi = wilson_interval(k, v.size, confidence)
    return MonteCarlo(
        threshold=float(threshold),
        direction=direction,
        p=k / v.size if v.size else float("nan"),
        ci=(lo, hi),
        count=k,
        n=int(n),
        n_ok=int(v.size),
        n_failed=int(n - v.size),
        solver_calls=int(calls),
        confidence=confidence,
    )


def reliability(
    study,
    *,
    thresholds: Sequence[float] = (),
    direction: str = "below",
    targets: Sequence[float] = TARGETS,
    n_mc: int = 20000,
    n_is: int = 2000,
    seed: int | None = None,
    confidence: float = 0.95,
    problem: ReliabilityProblem | None = None,
) -> ReliabilityResult:
    """MC, FORM and IS of P(MLRF below/above F) for each threshold.

    Without ``thresholds`` one threshold per target P is chosen: the MC quantile where the MC
    run has at least MIN_MC_HITS hits at that P, else the inverse-FORM threshold (FORM P equal
    to the target). ``n_mc = 0`` skips Monte Carlo; ``n_is = 0`` skips importance sampling.
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    _sign(direction)
    if n_mc < 0 or n_is < 0:
        raise ValueError(f"sample counts must be >= 0; got n_mc={n_mc}, n_is={n_is}")
    if not thresholds and not targets:
        raise ValueError("give thresholds or target probabilities")
    for p in targets:
        if not 0.0 < p < 1.0:
            raise ValueError(f"target probabilities must be in (0, 1); got {p}")
    prob = problem or ReliabilityProblem(study)
    study = prob.study
    seed = study.seed if seed is None else int(seed)
    values, mc_calls = np.empty(0), 0
    if n_mc:
        values, _, mc_calls = prob.monte_carlo_values(n_mc, seed)
    chosen: list[tuple[float, float | None, str]] = [(float(f), None, "user") for f in thresholds]
    selection = 0
    if not thresholds:
        for p in targets:
            if values.size and p * values.size >= MIN_MC_HITS:
                q = p if direction == "below" else 1.0 - p
                chosen.append((float(np.quantile(values, q)), p, "mc-quantile"))
            else:
                f, calls = prob.threshold_for(p, direction)
                selection += calls
                chosen.append((f, p, "inverse-form"))
    rows = []
    for k, (f, p, how) in enumerate(chosen):
        mc = mc_estimate(values, n_mc, mc_calls, f, direction, confidence) if n_mc else None
        form, x_star = prob.form(f, direction)
        imp = None
        if n_is:
            imp = prob.importance(f, direction, form.u_star, n_is, seed + IS_SEED_OFFSET + k)
        rows.append(ThresholdResult(f, direction, p, how, mc, form, x_star, imp))
    return ReliabilityResult(
        names=prob.names,
        rows=tuple(rows),
        mc_values=np.sort(values),
        n_mc=n_mc,
        n_is=n_is,
        seed=seed,
        correlated=prob.transform.chol is not None,
        selection_calls=selection,
        solver_calls=prob.solver_calls,
        study_source=study.source,
        study_hash=study.content_hash(),
        model=study.model,
        formulation=study.formulation,
        rule=study.rule,
    )
