"""P(MLRF < F) (or > F) of a study by Monte Carlo, FORM, SORM, importance sampling, subset
simulation and NAIS.

- Monte Carlo: iid points (the ``mc`` design of :mod:`jaxvib.sampling`, keyed by the study
  seed) through the study's input map; P with a Wilson interval over the usable rows. A
  threshold chosen for a target P is the quantile of a *separate* sample (its own stream,
  ``SELECT_SEED_OFFSET``): the quantile of the very sample that then estimates P makes that
  estimate near the target by construction.
- FORM: the design point in standard-normal space by iHL-RF
  (:func:`jaxvib.estimators.reliability.form.form_ihlrf`) on g(u) = s (MLRF(x(u)) - F),
  s = +1 for ``below`` and -1 for ``above``, with the evaluator's exact dMLRF/dx taken through
  the Nataf map (:mod:`jaxvib.analysis.reliability.transform`): correlated inputs (a Gaussian
  copula, ``study.correlation``) enter as z = L u. beta, P = Phi(-beta), alpha_i^2 (for
  correlated inputs the alpha refer to the independent u_j, j in the inputs' order).
- Importance sampling: N(u*, I) at FORM's design point. Both sample or linearise one failure
  region only, and say so (``regions_found`` 1 and a warning).
- Subset simulation (:mod:`jaxvib.estimators.reliability.subset`) and NAIS
  (:mod:`jaxvib.estimators.reliability.nais`) on the same g(u): they find every region their
  levels reach, and report them. NAIS is the recommended estimate where it converged (its
  interval's coverage on analytic limit states and on the default study's three thresholds:
  ``experiments/reliability/TABLE.md``), else subset simulation, else MC.
- Multi-start FORM: iHL-RF from the origin and from the most probable failure point of each
  region the samplers found; every distinct design point and the series-system bounds.
- SORM at each design point from the exact Hessian of the MLRF
  (:mod:`jaxvib.analysis.reliability.hessian`) taken through the Nataf map.

The methods are :mod:`jaxvib.estimators`' functions of a limit-state callable; this module and
:mod:`jaxvib.analysis.reliability.problem` give them the study's.

Every design evaluated is counted as one solver call. Rows whose status is not usable
(:func:`jaxvib.status.usable`: ok and, by default, mixed) enter no estimate: MC, IS,
subset simulation and NAIS report how many were left out, FORM's line search steps back.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from jaxvib.analysis.reliability.problem import ReliabilityProblem, direction_sign
from jaxvib.analysis.steps import ProgressCallback, report
from jaxvib.estimators.reliability.form import (
    SINGLE_POINT_WARNING,
    FormResult,
    ImportanceSampling,
)
from jaxvib.estimators.reliability.nais import NaisResult, nais
from jaxvib.estimators.reliability.series import MultiFormResult, multi_start_form
from jaxvib.estimators.reliability.sorm import SormResult, series_sorm, sorm
from jaxvib.estimators.reliability.subset import SubsetResult, subset_simulation
from jaxvib.estimators.summary import wilson_interval
from jaxvib.jaxsetup import configure
from jaxvib.study import Study

TARGETS = (1e-1, 1e-2, 1e-4)
MIN_MC_HITS = 50  # a target P is set from an MC quantile only if n P >= this, else inverse FORM
IS_SEED_OFFSET = 0x15  # IS draws a stream apart from the study's own rows
SELECT_SEED_OFFSET = 0x5E1EC7  # the sample that chooses thresholds, apart from the one estimating
SUBSET_SEED_OFFSET, NAIS_SEED_OFFSET = 0x5B, 0xA15


def threshold_seed(seed: int, offset: int, threshold: float, direction: str) -> int:
    """The seed of one method's stream at one threshold: keyed by (seed, method offset, the
    threshold's float64 bits, direction), never by its position in the list, so one line of a
    table is reproduced by running its threshold alone."""
    bits = int(np.float64(threshold).view(np.uint64))
    key = [int(seed), int(offset), bits >> 32, bits & 0xFFFFFFFF, DIRECTION_KEY[direction]]
    return int(np.random.SeedSequence(key).generate_state(1, np.uint32)[0])


DIRECTION_KEY = {"below": 0, "above": 1}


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

    @property
    def conditional(self) -> str | None:
        """What P is conditional on when rows were left out (None when it uses every row)."""
        if not self.n_failed:
            return None
        return f"conditional on status ok or mixed: {self.n_ok} of {self.n} rows"


@dataclass(frozen=True)
class ThresholdResult:
    """MC, FORM and IS at one threshold; ``target`` the P it was chosen for (or None)."""

    threshold: float
    direction: str
    target: float | None
    chosen_by: str  # "user", "mc-quantile" (of the independent selection sample) or "inverse-form"
    mc: MonteCarlo | None
    form: FormResult
    x_star: dict[str, float]
    importance: ImportanceSampling | None
    subset: SubsetResult | None = None
    nais: NaisResult | None = None
    multi_form: MultiFormResult | None = None
    sorm: tuple[SormResult, ...] = ()  # one per multi-start design point
    sorm_series: float = float("nan")  # their union to second order
    sorm_calls: int = 0
    regions_x: tuple[dict[str, float], ...] = ()  # the recommended method's regions, in x
    design_points_x: tuple[dict[str, float], ...] = ()  # the multi-start design points, in x
    sorm_skipped: str = ""  # why SORM has no value at this threshold ("" where it has one)

    @property
    def warnings(self) -> tuple[str, ...]:
        """'METHOD: why' for every method here that failed, did not converge or whose result
        is degenerate (the one-design-point caveat of FORM and IS is in ``form.warnings``)."""
        out = []
        if not self.form.converged:
            out.append(f"FORM: did not converge ({self.form.message}); P is not FORM's")
        mf = self.multi_form
        failures = [w for w in (mf.warnings if mf else ()) if w != SINGLE_POINT_WARNING]
        out += [f"FORM-multi: {w}" for w in failures]
        if self.sorm_skipped:
            out.append(f"SORM: not computed: {self.sorm_skipped}")
        out += [f"SORM: {w}" for x in self.sorm for w in x.warnings]
        for m in (self.subset, self.nais):
            out += [f"{m.method}: {w}" for w in (m.warnings if m else ())]
        return tuple(out)

    @property
    def recommended(self):
        """The estimate to quote: NAIS, else subset simulation, each only where it converged,
        else MC (None without any)."""
        for m in (self.nais, self.subset):
            if m is not None and m.converged:
                return m
        return self.mc


@dataclass(frozen=True)
class ReliabilityResult:
    names: tuple[str, ...]
    rows: tuple[ThresholdResult, ...]
    mc_values: np.ndarray  # the ok MC MLRF values (Hz), for the exceedance curve
    n_mc: int
    n_is: int
    n_select: int
    seed: int
    correlated: bool
    selection_calls: int  # solves spent choosing thresholds (selection sample, inverse FORM)
    solver_calls: int  # all solves of the analysis
    study_source: str
    study_hash: str
    model: str
    formulation: str
    rule: str

    @property
    def warnings(self) -> tuple[str, ...]:
        """Every threshold's failures (:attr:`ThresholdResult.warnings`), each prefixed by its
        threshold: empty only where every method ran and converged."""
        return tuple(
            f"{r.direction} {r.threshold:.6g} Hz: {w}" for r in self.rows for w in r.warnings
        )

    def to_frame(self):
        """One row per threshold: the MC, FORM and IS estimates side by side (NaN where a
        method was skipped)."""
        import pandas as pd

        nan = float("nan")
        rows = []
        for r in self.rows:
            mc, form, is_ = r.mc, r.form, r.importance
            rows.append(
                {
                    "threshold_hz": r.threshold, "direction": r.direction, "target": r.target,
                    "chosen_by": r.chosen_by,
                    "mc_p": mc.p if mc else nan,
                    "mc_lo": mc.ci[0] if mc else nan, "mc_hi": mc.ci[1] if mc else nan,
                    "form_beta": form.beta, "form_p": form.p, "form_converged": form.converged,
                    "is_p": is_.p if is_ else nan,
                    "is_lo": is_.ci[0] if is_ else nan, "is_hi": is_.ci[1] if is_ else nan,
                }
            )  # fmt: skip
        return pd.DataFrame(rows)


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


def _stepper(progress, steps: list[str], n_thresholds: int):
    """``step(k, f, method)``: report the start of ``method`` at threshold ``k`` (F = ``f``)."""
    total = n_thresholds * len(steps)

    def step(k: int, f: float, method: str) -> None:
        report(progress, f"F = {f:.4g} Hz: {method}", k * len(steps) + steps.index(method), total)

    return step


def reliability(
    study: Study,
    *,
    thresholds: Sequence[float] = (),
    direction: str = "below",
    targets: Sequence[float] = TARGETS,
    n_mc: int = 20000,
    n_select: int | None = None,
    n_is: int = 2000,
    n_subset: int = 1000,
    n_nais: int = 1000,
    n_nais_final: int = 2000,
    with_sorm: bool = True,
    seed: int | None = None,
    confidence: float = 0.95,
    problem: ReliabilityProblem | None = None,
    progress: ProgressCallback | None = None,
) -> ReliabilityResult:
    """MC, FORM, IS, subset simulation, NAIS, multi-start FORM and SORM of P(MLRF below/above
    F) for each threshold.

    Without ``thresholds`` one threshold per target P is chosen: the quantile of an independent
    selection sample of ``n_select`` points (default ``n_mc``) where it has at least
    MIN_MC_HITS hits at that P, else the inverse-FORM threshold (FORM P equal to the target).
    A count of 0 skips that method (``n_subset`` points per level, ``n_nais`` per NAIS level
    and ``n_nais_final`` in its estimating sample). ``progress(phase, done, total)`` hears of
    each method started, counted in (threshold, method) steps (:mod:`jaxvib.analysis.steps`).
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    direction_sign(direction)
    n_select = n_mc if n_select is None else int(n_select)
    _check_counts(
        thresholds, targets, n_mc=n_mc, n_select=n_select, n_is=n_is, n_subset=n_subset,
        n_nais=n_nais, n_nais_final=n_nais_final,
    )  # fmt: skip
    prob = problem or ReliabilityProblem(study)
    study = prob.study
    seed = study.seed if seed is None else int(seed)
    values, mc_calls = np.empty(0), 0
    if n_mc:
        report(progress, "compiling and Monte Carlo", 0, None)
        values, _, mc_calls = prob.monte_carlo_values(n_mc, seed)
    chosen: list[tuple[float, float | None, str]] = [(float(f), None, "user") for f in thresholds]
    selection = 0
    if not thresholds:
        picked, selection = _chosen_for_targets(prob, targets, direction, n_select, seed)
        chosen += picked
    options = {
        "n_is": n_is,
        "n_subset": n_subset,
        "n_nais": n_nais,
        "n_nais_final": n_nais_final,
        "with_sorm": with_sorm,
        "confidence": confidence,
    }
    rows = []
    steps = [m for m, n in (("FORM", 1), ("IS", n_is), ("subset", n_subset), ("NAIS", n_nais),
                            ("multi-start FORM", 1), ("SORM", with_sorm)) if n]  # fmt: skip
    step = _stepper(progress, steps, len(chosen))
    for k, (f, p, how) in enumerate(chosen):
        step(k, f, "FORM")
        mc = mc_estimate(values, n_mc, mc_calls, f, direction, confidence) if n_mc else None
        started = functools.partial(step, k, f)
        rows.append(_threshold_row(prob, f, direction, p, how, mc, seed, started, **options))
    report(progress, "done", len(chosen) * len(steps), len(chosen) * len(steps))
    return ReliabilityResult(
        names=prob.names,
        rows=tuple(rows),
        mc_values=np.sort(values),
        n_mc=n_mc,
        n_is=n_is,
        n_select=n_select if not thresholds else 0,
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


def _check_counts(thresholds, targets, **counts) -> None:
    """A ValueError for a negative sample count, NAIS or subset counts they cannot run with,
    neither thresholds nor targets, or a target probability outside (0, 1)."""
    n_nais, n_nais_final, n_subset = counts["n_nais"], counts["n_nais_final"], counts["n_subset"]
    bad = {k: v for k, v in counts.items() if v < 0}
    if bad:
        raise ValueError(f"sample counts must be >= 0; got {bad}")
    if n_nais and n_nais_final < 2:
        raise ValueError(f"n_nais_final must be >= 2 with NAIS; got {n_nais_final}")
    if n_subset and (n_subset < 20 or n_subset % 10):
        raise ValueError(f"n_subset must be a multiple of 10 (p0 = 0.1), >= 20; got {n_subset}")
    if not thresholds and not targets:
        raise ValueError("give thresholds or target probabilities")
    for p in targets:
        if not 0.0 < p < 1.0:
            raise ValueError(f"target probabilities must be in (0, 1); got {p}")


def _chosen_for_targets(prob, targets, direction, n_select, seed):
    """One (threshold, target, how chosen) per target P: the quantile of the independent
    selection sample where it has MIN_MC_HITS hits at P, else inverse FORM; and the solves
    the choice took."""
    chosen, picked, selection = [], np.empty(0), 0
    if n_select and any(p * n_select >= MIN_MC_HITS for p in targets):
        picked, _, selection = prob.monte_carlo_values(n_select, seed + SELECT_SEED_OFFSET)
    for p in targets:
        if picked.size and p * picked.size >= MIN_MC_HITS:
            q = p if direction == "below" else 1.0 - p
            chosen.append((float(np.quantile(picked, q)), p, "mc-quantile"))
        else:
            f, calls = prob.threshold_for(p, direction)
            selection += calls
            chosen.append((f, p, "inverse-form"))
    return chosen, selection


def _threshold_row(prob, f, direction, p, how, mc, seed, started, *, n_is, n_subset, n_nais,
                   n_nais_final, with_sorm, confidence) -> ThresholdResult:  # fmt: skip
    """Every method but MC at one threshold, each on its own stream keyed by the threshold
    (:func:`threshold_seed`); ``started(method)`` hears of each method begun after FORM."""
    d = len(prob.names)
    form, x_star = prob.form(f, direction)
    imp = None
    if n_is:
        started("IS")
        s_is = threshold_seed(seed, IS_SEED_OFFSET, f, direction)
        imp = prob.importance(f, direction, form.u_star, n_is, s_is, confidence)
    g = prob.values(f, direction)
    sub = nai = None
    if n_subset:
        started("subset")
        s_sub = threshold_seed(seed, SUBSET_SEED_OFFSET, f, direction)
        sub = subset_simulation(g, d, n=n_subset, seed=s_sub, confidence=confidence)
    if n_nais:
        started("NAIS")
        s_nais = threshold_seed(seed, NAIS_SEED_OFFSET, f, direction)
        nai = nais(g, d, n=n_nais, n_final=n_nais_final, seed=s_nais, confidence=confidence)
    starts = [np.zeros(d)] + [r.u_min for m in (sub, nai) if m for r in m.regions]
    started("multi-start FORM")
    multi = multi_start_form(prob.limit_state(f, direction), d, np.array(starts))
    sorms, sorm_calls, series, skipped = [], 0, float("nan"), ""
    if with_sorm and not multi.points:
        skipped = "no FORM start converged to a design point"
    elif with_sorm:
        started("SORM")
        for point in multi.points:
            grad, hess, note = prob.hessian_u(point.u_star, direction)
            sorm_calls += 1
            res = sorm(point, grad, hess, solver_calls=1)
            sorms.append(replace(res, warnings=(*res.warnings, note)) if note else res)
        series = series_sorm(sorms, multi.pair_tails)
    best = nai or sub
    return ThresholdResult(
        f, direction, p, how, mc, form, x_star, imp,
        subset=sub, nais=nai, multi_form=multi, sorm=tuple(sorms), sorm_series=series,
        sorm_calls=sorm_calls,
        regions_x=tuple(prob.x_of(r.u_min) for r in best.regions) if best else (),
        design_points_x=tuple(prob.x_of(pt.u_star) for pt in multi.points),
        sorm_skipped=skipped,
    )  # fmt: skip
