"""A study's MLRF: Sobol indices, DGSM and linear shares from one Saltelli design.

Sobol indices use every base row whose N (d + 2) designs are all usable
(:func:`jaxvib.status.usable`: ``ok`` and, unless ``keep_mixed=False``, ``mixed``; a
frequency is continuous across a repeated eigenvalue, so clustered samples stay in). Gradient
statistics obey :data:`GRADIENT_RULE`: at a selected eigenvalue that is repeated (the evaluator's
``mlrf_cluster > 1``) the frequency has no gradient (only directional derivatives; the
evaluator's ``grad_*`` there is the cluster mean's), so those A rows, and rows that are not
usable, are left out of DGSM and the linear shares and counted (``n_flagged``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from jaxvib.analysis.provenance import study_provenance
from jaxvib.analysis.saltelli import adaptive_sobol
from jaxvib.analysis.steps import ProgressCallback, evaluate_in_steps
from jaxvib.core.mlrf import parse_rule
from jaxvib.estimators.dgsm import DgsmResult, dgsm, poincare_constant
from jaxvib.estimators.sobol import DEFAULT_BOOTSTRAP, DEFAULT_CONFIDENCE, SobolResult, finite_rows
from jaxvib.estimators.sobol_memory import check_memory
from jaxvib.estimators.subset import Conditional, conditional_of
from jaxvib.estimators.summary import LOW_FRAME_FRACTION, LOW_FRAME_SHARE
from jaxvib.jaxsetup import configure
from jaxvib.models import get_model
from jaxvib.status import Status, usable
from jaxvib.study import Study

if TYPE_CHECKING:
    from jaxvib.evaluate import BatchEvaluator

GRADIENT_RULE_NAME = "exclude-clustered"
GRADIENT_RULE = (
    "DGSM and linear shares use the usable A rows (status ok, and mixed unless dropped) with "
    "mlrf_cluster == 1; rows at a repeated selected eigenvalue (mlrf_cluster > 1: no gradient "
    "exists there) and rows that are not usable are excluded and counted"
)


@dataclass(frozen=True)
class StudySensitivity:
    """Sobol indices, DGSM bounds and linear shares of one study's MLRF (same design).

    ``sobol`` from f on A, B, AB_i; ``dgsm`` from the per-sample gradients at the A rows that
    :data:`GRADIENT_RULE` keeps; ``labels`` counts the label of the selected MLRF mode over the
    A rows; ``n_flagged`` A rows at a cluster, ``n_not_ok`` A rows not ok (both excluded
    from the gradient statistics); ``low_frame_fraction`` the share of ok evaluations whose
    mode has < 1 % frame energy; provenance fields say which study, rule, N, seed and design;
    ``conditional`` is None when the indices use every base row, else what they are
    conditional on (the base rows whose evaluations all have the statuses used, with the
    shift of each input's mean over the A rows kept): indices on such a subset are not a
    variance decomposition over the study's inputs, whose product the subset no longer is.
    """

    sobol: SobolResult
    dgsm: DgsmResult
    distributions: tuple[str, ...]
    labels: dict[str, int]
    study_hash: str
    seed: int
    sequence: str
    converged: bool
    target_halfwidth: float | None
    n_evaluations: int
    n_failed: int
    rule_name: str = ""
    rule_text: str = ""
    n_flagged: int = 0
    n_not_ok: int = 0
    low_frame_fraction: float = 0.0
    steps: tuple[SobolResult, ...] = ()  # the result at every doubling (convergence history)
    keep_mixed: bool = True
    n_mixed: int = 0  # evaluations with status mixed (kept or dropped per keep_mixed)
    conditional: Conditional | None = None

    @property
    def low_frame_warning(self) -> str | None:
        """The warning to print when the selected mode is rarely a frame mode, else None."""
        if self.low_frame_fraction <= LOW_FRAME_FRACTION:
            return None
        return (
            f"warning: in {self.low_frame_fraction:.1%} of the ok evaluations the selected mode "
            f"(rule {self.rule_name} = {self.rule_text}) carries < {LOW_FRAME_SHARE:.0%} of its "
            "kinetic energy in the model's frame bodies: the MLRF there is not a frame mode"
        )

    def rows(self) -> list[dict]:
        """One tidy row per varied input: S1 / ST with their intervals, DGSM, linear share."""
        s, g = self.sobol, self.dgsm
        return [
            {
                "parameter": name,
                "distribution": self.distributions[i],
                "S1": float(s.s1[i]),
                "S1_lo": float(s.s1_ci[i, 0]),
                "S1_hi": float(s.s1_ci[i, 1]),
                "ST": float(s.st[i]),
                "ST_lo": float(s.st_ci[i, 0]),
                "ST_hi": float(s.st_ci[i, 1]),
                "dgsm_nu": float(g.nu[i]),
                "dgsm_bound": float(g.bound[i]),
                "linear_share": float(g.linear_share[i]),
                "mean_gradient": float(g.mean_gradient[i]),
                "n_gradient_rows": int(g.n),
            }
            for i, name in enumerate(s.names)
        ]

    def to_frame(self):
        """:meth:`rows` as a pandas DataFrame indexed by parameter."""
        import pandas as pd

        return pd.DataFrame(self.rows()).set_index("parameter")

    def metadata(self) -> dict[str, str]:
        """Provenance as string key-values (for Parquet metadata and JSON)."""
        s = self.sobol
        return {
            **study_provenance(self),
            "n": str(s.n),
            "n_dropped": str(s.n_dropped),
            "n_evaluations": str(self.n_evaluations),
            "n_failed": str(self.n_failed),
            "n_flagged_cluster": str(self.n_flagged),
            "n_not_ok_a_rows": str(self.n_not_ok),
            "keep_mixed": str(self.keep_mixed).lower(),
            "n_mixed": str(self.n_mixed),
            "gradient_rule_name": GRADIENT_RULE_NAME,
            "gradient_rule": GRADIENT_RULE,
            "low_frame_fraction": repr(self.low_frame_fraction),
            "seed": str(self.seed),
            "sequence": self.sequence,
            "n_boot": str(s.n_boot),
            "confidence": repr(s.confidence),
            "variance_hz2": repr(s.variance),
            "mean_hz": repr(s.mean),
            "converged": str(self.converged).lower(),
            "target_halfwidth": repr(self.target_halfwidth),
            "second_order": str(s.s2 is not None).lower(),
            "conditional": "" if self.conditional is None else self.conditional.label,
            "estimators": "S1 Saltelli 2010, ST Jansen 1999, S2 Saltelli 2002, "
            "DGSM Sobol-Kucherenko 2009",
        }


def study_sensitivity(
    study: Study,
    *,
    n: int,
    target_halfwidth: float | None = None,
    max_n: int | None = None,
    n_boot: int = DEFAULT_BOOTSTRAP,
    confidence: float = DEFAULT_CONFIDENCE,
    evaluator: BatchEvaluator | None = None,
    on_step: Callable[[SobolResult], None] | None = None,
    second_order: bool = False,
    keep_mixed: bool = True,
    progress: ProgressCallback | None = None,
) -> StudySensitivity:
    """Sobol indices (with bootstrap CIs, optionally grown to a target) and DGSM of the MLRF.

    The Saltelli base points come from :func:`jaxvib.sampling.unit_samples` (the study's
    Sobol design when ``study.design == "sobol"``, else its counter-keyed MC stream: an LHS
    cannot be doubled without re-drawing it); each varied input maps its column through its
    ``ppf``. ``n`` is the first number of base rows (N (d + 2) MLRF evaluations), doubled up
    to ``max_n`` until every half-width < ``target_halfwidth``; a design whose memory estimate
    does not fit is refused first. ``evaluator``: a `jaxvib.BatchEvaluator` of the study with
    gradients on (built if None). A design that is not ok drops its base row from the Sobol
    estimators; gradient statistics follow :data:`GRADIENT_RULE`. ``second_order`` adds the
    BA_i matrices and S2 (N (2d + 2) evaluations). ``keep_mixed=False`` treats ``mixed``
    evaluations as failed (their base rows dropped), for the comparison with them kept.
    ``progress(phase, done, total)`` hears of each step of each design's evaluations
    (:mod:`jaxvib.analysis.steps`).
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    study = _checked(study, n, max_n, second_order)
    rule = parse_rule(study.rule, get_model(study.model))
    if evaluator is None:
        from jaxvib.evaluate import BatchEvaluator

        evaluator = BatchEvaluator(study)
    names = study.varied_names
    if not names:
        raise ValueError(f"{study.source}: the study varies no parameter")
    sequence = "sobol" if study.design == "sobol" else "random"
    per_row = 2 * len(names) + 2 if second_order else len(names) + 2
    tally = _Tally(names, keep_mixed)

    def evaluate(x: np.ndarray) -> np.ndarray:
        out = evaluate_in_steps(
            evaluator,
            {name: x[:, i] for i, name in enumerate(names)},
            progress=progress,
            phase=f"evaluating N = {x.shape[0] // per_row}",
        )
        return tally.add(out, x.shape[0] // per_row)

    grown = adaptive_sobol(
        evaluate,
        [v.ppf for v in study.varied],
        names=names,
        n_start=n,
        target_halfwidth=target_halfwidth,
        max_n=max_n if max_n is not None else n,
        seed=study.seed,
        sequence=sequence,
        n_boot=n_boot,
        confidence=confidence,
        on_step=on_step,
        second_order=second_order,
    )
    return StudySensitivity(
        sobol=grown.result,
        dgsm=_dgsm_of(study, tally, grown.result.variance),
        distributions=tuple(v.distribution for v in study.varied),
        labels=tally.label_counts(),
        study_hash=study.content_hash(),
        seed=int(study.seed),
        sequence=sequence,
        converged=grown.converged,
        target_halfwidth=target_halfwidth,
        n_evaluations=grown.n * per_row,
        n_failed=tally.failed,
        rule_name=rule.name,
        rule_text=rule.text,
        n_flagged=tally.cluster,
        n_not_ok=tally.not_ok,
        low_frame_fraction=tally.low / tally.ok if tally.ok else 0.0,
        steps=grown.steps,
        keep_mixed=keep_mixed,
        n_mixed=tally.mixed,
        conditional=_conditional(grown, names, keep_mixed),
    )


def _checked(study: Study, n: int, max_n: int | None, second_order: bool) -> Study:
    """The study with gradients on; a ValueError for correlated inputs or a design whose
    memory estimate does not fit."""
    if not study.independent:
        raise ValueError(
            f"{study.source}: Sobol indices and the Saltelli design assume independent inputs, "
            "and this study's [correlation] block correlates them (a variance decomposition "
            "into per-input shares is not unique then); use `jaxvib shapley` (Shapley "
            "effects, defined for dependent inputs), or run the study and use `jaxvib "
            "analyse RUN_DIR` (given-data indices; active subspaces and DGSM in the copula's "
            "independent normal space), or drop the correlation"
        )
    if not study.gradients:
        study = study.replace(gradients=True)
    check_memory(
        max(n, max_n or n), len(study.varied), study.n_frequencies, second_order=second_order
    )
    return study


class _Tally:
    """What the Saltelli design's evaluations leave for the gradient statistics and the
    counts: the gradients and mode labels of each call's new A rows, with which of them
    :data:`GRADIENT_RULE` keeps."""

    def __init__(self, names, keep_mixed: bool):
        self.names, self.keep_mixed = names, keep_mixed
        self.grads, self.labels, self.keep = [], [], []
        self.failed = self.ok = self.low = self.mixed = 0  # over every evaluation
        self.cluster = self.not_ok = 0  # over the A rows

    def add(self, out, m: int) -> np.ndarray:
        """Count one call's evaluations ``out`` (its first ``m`` rows the new A rows); its
        MLRF, NaN where not usable."""
        ok = usable(out["status"], keep_mixed=self.keep_mixed)
        self.mixed += int(np.count_nonzero(np.asarray(out["status"]) == Status.MIXED))
        cluster = np.asarray(out.get("mlrf_cluster", np.ones(ok.size)))[:m]
        self.grads.append(out.gradient_of(self.names)[:m])
        self.labels.append(out["mlrf_label"][:m])
        clustered = ok[:m] & (cluster > 1)
        self.keep.append(ok[:m] & ~clustered)
        self.cluster += int(np.count_nonzero(clustered))
        self.not_ok += int(np.count_nonzero(~ok[:m]))
        self.failed += int(np.count_nonzero(~ok))
        self.ok += int(np.count_nonzero(ok))
        if "mlrf_frame_share" in out:
            self.low += int(np.count_nonzero(ok & (out["mlrf_frame_share"] < LOW_FRAME_SHARE)))
        return np.where(ok, out["mlrf_hz"], np.nan)

    def gradients(self) -> np.ndarray:
        """The A rows' gradients, NaN in the rows :data:`GRADIENT_RULE` leaves out."""
        grads = np.concatenate(self.grads)
        grads[~np.concatenate(self.keep)] = np.nan  # dgsm drops non-finite rows
        return grads

    def label_counts(self) -> dict[str, int]:
        """How often each label of the selected mode stands in the A rows, most often first."""
        labels, counts = np.unique(np.concatenate(self.labels).astype(str), return_counts=True)
        return {str(labels[i]): int(counts[i]) for i in np.argsort(-counts)}


def _dgsm_of(study: Study, tally: _Tally, output_variance: float) -> DgsmResult:
    """DGSM and linear shares of the kept A rows' gradients."""
    return dgsm(
        tally.gradients(),
        input_variances=[v.variance() for v in study.varied],
        poincare=[poincare_constant(v.distribution, v.variance(), v.args) for v in study.varied],
        output_variance=output_variance,
        names=study.varied_names,
    )


def _conditional(grown, names, keep_mixed: bool) -> Conditional | None:
    """What the indices are conditional on: the base rows all of whose evaluations are
    usable (None when that is every row)."""
    kept = finite_rows(grown.fa, grown.fb, grown.fab)
    if grown.fba is not None:
        kept &= np.all(np.isfinite(grown.fba), axis=1)
    return conditional_of(
        {name: grown.a[:, i] for i, name in enumerate(names)}, kept,
        ("ok", "mixed") if keep_mixed else ("ok",), "base rows",
    )  # fmt: skip
