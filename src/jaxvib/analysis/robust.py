"""Robust design: choose design variables to maximise a statistic of the MLRF under tolerances.

Sample-average approximation with common random numbers: the tolerance inputs are drawn ONCE
as unit points u (the study's design and seed) and mapped x = F^-1(u), so the Monte-Carlo
statistic S(d) is a deterministic, piecewise-smooth function of the design d. Its gradient is
the exact pathwise one: each sample's d mlrf / d d comes from autodiff through the eigenvalue
(:func:`jaxvib.evaluate.make_evaluator` with the design variables as inputs), and

- ``mean``: S = mean f_i, dS = mean g_i;
- ``mean-ksd``: S = mean - k sd (ddof 1), dS = mean g - k sum (f_i - mean) g_i / ((n-1) sd);
- ``quantile``: the Harrell-Davis smoothed quantile S = sum_i w_i f_(i) with Beta weights
  w_i = I_{i/n}(q(n+1), (1-q)(n+1)) - I_{(i-1)/n}(...); dS = sum_i w_i g_(i) (the ranking is
  locally constant, and where it changes the swapped values are equal, so S is continuous);
- ``prob-below``: minimise P(f < F) smoothed by a logistic indicator, P_h = mean s((F - f_i)/h)
  with s(z) = 1/(1 + e^-z); h is fixed before the search (default 0.25 x the sd of f at the
  start design, times n^-1/5); dP_h = -mean s'(z_i) g_i / h.

The optimiser is scipy's L-BFGS-B on normalised design coordinates z in [0, 1]. The search
counts a row with no usable MLRF (status neither ok nor mixed) as 0 Hz with zero gradient, so
it cannot gain by pushing rows out of the rule; every reported statistic uses usable rows. The
improvement is verified on an independent fresh Monte-Carlo sample (another seed), start and
optimum evaluated on the SAME fresh rows (paired, rows usable for both), with a paired
bootstrap interval; ``prob-below`` is verified with the exact (unsmoothed) indicator.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from jaxvib import sampling
from jaxvib.analysis.robust_statistics import (
    STATISTICS,
    Statistic,
    exact_statistic,
    harrell_davis_weights,
    statistic_value,
)
from jaxvib.analysis.steps import report
from jaxvib.evaluate import compiled_batch
from jaxvib.jaxsetup import configure
from jaxvib.models import Model, get_model, input_value
from jaxvib.status import usable
from jaxvib.study import Study, VariedParameter

MAX_BATCH = 1024  # samples per compiled call (memory; see evaluate.compiled.max_batch)
ACTIVE_TOL = 1e-6  # a normalised coordinate within this of 0 or 1 sits on its bound

__all__ = [
    "STATISTICS", "DesignVariable", "HistoryRow", "RobustProblem", "RobustResult",
    "SampleEvaluator", "Statistic", "Verification", "exact_statistic", "harrell_davis_weights",
    "optimise", "problem_from_study", "statistic_value", "tolerance_rows", "verify",
]  # fmt: skip


@dataclass(frozen=True)
class DesignVariable:
    """A design variable: the parameters it sets (target = x + offset) and its bounds (SI)."""

    name: str
    targets: Mapping[str, float]
    low: float
    high: float
    start: float


@dataclass(frozen=True)
class RobustProblem:
    """Everything the search needs; built from a study by :func:`problem_from_study`."""

    model: Model
    formulation: str
    rule: str
    nominal: Mapping[str, float]
    design: tuple[DesignVariable, ...]
    tolerances: tuple[VariedParameter, ...]
    sample_design: str = "sobol"
    seed: int = 0
    correlation: np.ndarray | None = None  # Gaussian-copula R over ``tolerances`` (or None)


@dataclass(frozen=True)
class HistoryRow:
    iteration: int
    statistic: float
    grad_norm: float  # norm of the gradient in normalised coordinates
    design: Mapping[str, float]


@dataclass(frozen=True)
class Verification:
    """The improvement measured on a fresh, independent MC sample (paired)."""

    n: int
    seed: int
    start: float
    optimum: float
    improvement: float  # optimum - start for maximised statistics, start - optimum otherwise
    ci: tuple[float, float]
    confidence: float
    n_ok_start: int
    n_ok_optimum: int
    n_both: int


@dataclass(frozen=True)
class RobustResult:
    statistic: Statistic
    design_names: tuple[str, ...]
    tolerance_names: tuple[str, ...]
    start: Mapping[str, float]
    optimum: Mapping[str, float]
    bounds: Mapping[str, tuple[float, float]]
    active_bounds: Mapping[str, str]  # name -> "low" | "high" (only those on a bound)
    gradient: Mapping[str, float]  # dS / d design at the optimum, per SI unit
    saa_start: float
    saa_optimum: float
    n_saa: int
    n_ok: int  # OK rows at the optimum
    n_ok_start: int
    history: tuple[HistoryRow, ...]
    converged: bool
    message: str
    n_function_evals: int
    n_solves: int
    verification: Verification | None
    bandwidth: float  # prob-below: the logistic width used (Hz); NaN otherwise

    def to_frame(self):
        """One row per design variable: start, optimum, bounds, the bound it sits on, dS/dx."""
        import pandas as pd

        cols = ["start", "optimum", "low", "high", "active_bound", "gradient"]
        rows = {n: (self.start[n], self.optimum[n], *self.bounds[n],
                    self.active_bounds.get(n, ""), self.gradient[n])
                for n in self.design_names}  # fmt: skip
        return pd.DataFrame.from_dict(rows, orient="index", columns=cols).rename_axis("variable")


def problem_from_study(
    study: Study,
    design: Sequence[str],
    *,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    start: Mapping[str, float] | None = None,
    rule: str | None = None,
) -> RobustProblem:
    """Design variables ``design`` (study inputs or model inputs/parameters) against the
    study's other varied inputs as tolerances. Bounds default to a varied input's support."""
    model = get_model(study.model)
    nominal = dict(study.parameters)
    varied = {v.name: v for v in study.varied}
    bounds = dict(bounds or {})
    start = dict(start or {})
    out = []
    for name in design:
        if name in varied:
            targets = dict(varied[name].targets)
            lo, hi = varied[name].support()
        else:
            try:
                targets = model.input_targets(name, nominal)
            except ValueError:
                raise ValueError(
                    f"design variable {name!r} is neither a study input nor a parameter or "
                    f"named input of {model.name}"
                ) from None
            lo = hi = float("nan")
        lo, hi = bounds.pop(name, (lo, hi))
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"design variable {name!r}: give finite bounds low < high in "
                             f"bounds[{name!r}]; got {lo}, {hi}")  # fmt: skip
        x0 = start.pop(name) if name in start else input_value(targets, nominal)
        out.append(DesignVariable(name, targets, float(lo), float(hi), float(np.clip(x0, lo, hi))))
    if bounds:
        raise ValueError(f"bounds given for {sorted(bounds)}, which are not design variables")
    keep = [i for i, v in enumerate(study.varied) if v.name not in design]
    tolerances = tuple(study.varied[i] for i in keep)
    if not tolerances:
        raise ValueError("no tolerance inputs left: every varied input is a design variable")
    # The copula's marginal over the tolerances is the copula of the sub-matrix; correlations
    # with design variables are dropped (a design variable is chosen, not drawn).
    corr = study.correlation
    corr = None if corr is None else np.asarray(corr)[np.ix_(keep, keep)]
    return RobustProblem(
        model, study.formulation, rule or study.rule, nominal, tuple(out), tolerances,
        study.design, study.seed, corr,
    )  # fmt: skip


class SampleEvaluator:
    """(design, tolerance) -> (mlrf, status, d mlrf / d design) over samples, through the one
    evaluate path (:func:`jaxvib.evaluate.compiled_batch`, compiled once per process), so a
    tracked rule's ambiguous samples get the same assignment and continuation as in a study."""

    def __init__(self, problem: RobustProblem, n: int):
        pr = problem
        inputs = {d.name: dict(d.targets) for d in pr.design}
        inputs.update({t.name: dict(t.targets) for t in pr.tolerances})
        self.problem = pr
        self.batch = int(min(n, MAX_BATCH))
        self._p = {k: float(v) for k, v in pr.nominal.items()}
        self._fn = compiled_batch(
            pr.model, formulation=pr.formulation, rule=pr.rule, inputs=inputs,
            n_frequencies=1, gradients=True, nominal=pr.nominal, batch_size=self.batch,
        )  # fmt: skip
        self.n_solves = 0

    def __call__(self, d: Mapping[str, float], tol: Mapping[str, np.ndarray]):
        """(f (n,), ok (n,), grads (n, n_design)) at design ``d`` for tolerance rows ``tol``."""
        names = [v.name for v in self.problem.design]
        n = len(next(iter(tol.values())))
        x = {k: np.asarray(v, dtype=np.float64) for k, v in tol.items()}
        x.update({k: np.full(n, float(d[k])) for k in names})
        out = self._fn(x, self._p)
        self.n_solves += n
        grads = out.gradient_of(names)
        return out["mlrf_hz"], usable(out["status"]), grads


def tolerance_rows(problem: RobustProblem, n: int, *, design: str, seed: int) -> dict:
    """n rows of the tolerance inputs: x = F^-1(u), u from the one unit-sample source
    (through the study's Gaussian copula when the tolerances are correlated)."""
    dists = {t.name: t.dist for t in problem.tolerances}
    return sampling.sample_inputs(design, dists, seed, 0, n, n, problem.correlation)


def optimise(
    problem: RobustProblem,
    statistic: Statistic | str,
    *,
    n: int = 1024,
    n_verify: int = 4096,
    verify_seed: int | None = None,
    max_iter: int = 50,
    tol: float = 1e-9,
    confidence: float = 0.95,
    n_boot: int = 2000,
    progress: Callable | None = None,
) -> RobustResult:
    """SAA search by L-BFGS-B (``progress``: :mod:`jaxvib.analysis.steps`), verified afresh."""
    configure()  # float64 before any array: see jaxvib.jaxsetup
    statistic = _checked_statistic(statistic)
    rows = tolerance_rows(problem, n, design=problem.sample_design, seed=problem.seed)
    search = _Search(problem, statistic, rows, SampleEvaluator(problem, n), n, progress, max_iter)
    dv, names, z0 = problem.design, search.names, search.z0
    search.record(z0)
    n_ok_start, s_start = search.counts(z0)
    res = optimize.minimize(
        search.fun, z0, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * len(dv),
        callback=search.record, options={"maxiter": max_iter, "ftol": tol, "gtol": 1e-8},
    )  # fmt: skip
    z = np.clip(res.x, 0.0, 1.0)
    _, gz = search.fun(z)
    n_ok, s_opt = search.counts(z)
    if search.history[-1].design != search.at(z):
        search.record(z)
    verification = None
    if n_verify > 0:
        seed = problem.seed + 1 if verify_seed is None else verify_seed
        verification = verify(problem, statistic, search.at(z0), search.at(z), n=n_verify,
                              seed=seed, confidence=confidence, n_boot=n_boot)  # fmt: skip
    sign, span = search.sign, search.span
    return RobustResult(
        statistic=statistic, design_names=names,
        tolerance_names=tuple(t.name for t in problem.tolerances),
        start=search.at(z0), optimum=search.at(z), bounds={v.name: (v.low, v.high) for v in dv},
        active_bounds=_active_bounds(names, z),
        gradient=dict(zip(names, sign * gz / span, strict=True)),
        saa_start=s_start, saa_optimum=s_opt, n_saa=n, n_ok=n_ok, n_ok_start=n_ok_start,
        history=tuple(search.history), converged=bool(res.success), message=str(res.message),
        n_function_evals=int(res.nfev), n_solves=search.ev.n_solves, verification=verification,
        bandwidth=search.h,
    )  # fmt: skip


def _checked_statistic(statistic: Statistic | str) -> Statistic:
    """The statistic (a kind alone: its defaults); a ValueError for an unknown kind, a
    quantile outside (0, 1) or prob-below without a finite threshold."""
    statistic = Statistic(statistic) if isinstance(statistic, str) else statistic  # a kind
    if statistic.kind not in STATISTICS:
        raise ValueError(f"statistic {statistic.kind!r}: use one of {', '.join(STATISTICS)}")
    if statistic.kind == "quantile" and not 0.0 < statistic.q < 1.0:
        raise ValueError(f"quantile q must be in (0, 1); got {statistic.q}")
    if statistic.kind == "prob-below" and not np.isfinite(statistic.below):
        raise ValueError("prob-below needs a finite threshold below=F (Hz)")
    return statistic


class _Search:
    """The SAA objective in normalised coordinates z (design = low + z span) on the fixed
    tolerance ``rows``: its value and gradient (the last design's kept), signed for a
    minimiser, and the history of the designs the optimiser reported."""

    def __init__(self, problem, statistic, rows, ev, n, progress, max_iter):
        dv = problem.design
        self.statistic, self.rows, self.ev, self.n = statistic, rows, ev, n
        self.progress, self.max_iter = progress, max_iter
        self.names = tuple(v.name for v in dv)
        self.lo = np.array([v.low for v in dv])
        self.span = np.array([v.high - v.low for v in dv])
        self.sign = -1.0 if statistic.maximise else 1.0
        self.z0 = (np.array([v.start for v in dv]) - self.lo) / self.span
        self.h = self._bandwidth()
        self.history: list[HistoryRow] = []
        self.cache: dict = {}

    def at(self, z) -> dict[str, float]:
        return dict(zip(self.names, self.lo + np.asarray(z) * self.span, strict=True))

    def _bandwidth(self) -> float:
        """prob-below's logistic width h: as given, else 0.25 sd n^-1/5 at the start."""
        statistic = self.statistic
        h = statistic.bandwidth
        if statistic.kind == "prob-below" and not np.isfinite(h):
            f0, ok0, _ = self.ev(self.at(self.z0), self.rows)
            h = 0.25 * float(np.std(f0[ok0])) * ok0.sum() ** -0.2
        return float(h) if statistic.kind == "prob-below" else float("nan")

    def fun(self, z):
        """(sign S, sign dS/dz) at z."""
        key = tuple(np.round(z, 15))
        if key not in self.cache:
            f, ok, g = self.ev(self.at(z), self.rows)
            # the search counts a row without a valid MLRF as 0 Hz (a failure, zero gradient)
            # so it cannot gain by pushing rows out of the rule; reports use OK rows only
            f, g = np.where(ok, f, 0.0), np.where(ok[:, None], g, 0.0)
            s, ds = statistic_value(self.statistic, f, g, self.h)
            if not np.isfinite(s) or not np.all(np.isfinite(ds)):
                raise ValueError(
                    f"statistic not finite at design {self.at(z)} ({ok.sum()}/{self.n} ok)"
                )
            s_ok = statistic_value(self.statistic, f[ok], None, self.h)[0]
            self.cache.clear()
            self.cache[key] = (s, ds * self.span, int(ok.sum()), s_ok)
        s, gz, _, _ = self.cache[key]
        return self.sign * s, self.sign * gz

    def counts(self, z) -> tuple[int, float]:
        """The usable rows and the statistic over them at z, the design last evaluated."""
        _, _, n_ok, s_ok = self.cache[tuple(np.round(z, 15))]
        return n_ok, s_ok

    def record(self, z) -> None:
        """The optimiser's callback: z joins the history (progress hears of it)."""
        history = self.history
        phase = "optimising" if history else "compiling"
        report(self.progress, phase, len(history), self.max_iter + 1)
        s, gz = self.fun(z)
        history.append(HistoryRow(len(history), self.sign * s, float(np.linalg.norm(gz)),
                                  self.at(z)))  # fmt: skip


def _active_bounds(names, z) -> dict[str, str]:
    """The design variables whose normalised coordinate sits on a bound."""
    active = {}
    for i, name in enumerate(names):
        if z[i] <= ACTIVE_TOL:
            active[name] = "low"
        elif z[i] >= 1.0 - ACTIVE_TOL:
            active[name] = "high"
    return active


def verify(problem, statistic, start, optimum, *, n, seed, confidence=0.95, n_boot=2000):
    """Paired comparison of two designs on n fresh MC rows (independent of the search)."""
    rows = tolerance_rows(problem, n, design="mc", seed=seed)
    ev = SampleEvaluator(problem, n)
    f0, ok0, _ = ev(start, rows)
    f1, ok1, _ = ev(optimum, rows)
    both = ok0 & ok1
    a, b = f0[both], f1[both]
    sign = 1.0 if statistic.maximise else -1.0
    diff = sign * (exact_statistic(statistic, b) - exact_statistic(statistic, a))
    rng = np.random.default_rng(seed)
    boot = np.empty(n_boot)
    for i in range(n_boot):
        idx = rng.integers(0, len(a), len(a))
        boot[i] = sign * (exact_statistic(statistic, b[idx]) - exact_statistic(statistic, a[idx]))
    alpha = 1.0 - confidence
    ci = (float(np.quantile(boot, alpha / 2)), float(np.quantile(boot, 1 - alpha / 2)))
    return Verification(
        n=n, seed=seed, start=exact_statistic(statistic, a), optimum=exact_statistic(statistic, b),
        improvement=float(diff), ci=ci, confidence=confidence, n_ok_start=int(ok0.sum()),
        n_ok_optimum=int(ok1.sum()), n_both=int(both.sum()),
    )  # fmt: skip
