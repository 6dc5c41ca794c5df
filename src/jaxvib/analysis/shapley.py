"""Shapley effects of a study's MLRF: the study's Gaussian copula drawn by
:func:`jaxvib.estimators.shapley.shapley_design`, evaluated in one batch, and estimated by
:func:`jaxvib.estimators.shapley.shapley_effects`; with ``target_halfwidth`` the permutations
double (each new block on its own stream, no point evaluated twice) until every interval's
half-width is below it, as ``jaxvib sensitivity --target-halfwidth`` grows N."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from jaxvib.analysis.provenance import study_provenance
from jaxvib.analysis.reliability.transform import NatafTransform
from jaxvib.analysis.steps import ProgressCallback, evaluate_in_steps
from jaxvib.core.mlrf import parse_rule
from jaxvib.estimators.shapley import (
    DEFAULT_CONFIDENCE,
    ShapleyDesign,
    ShapleyResult,
    shapley_design,
    shapley_effects,
)
from jaxvib.jaxsetup import configure
from jaxvib.models import get_model
from jaxvib.status import Status, usable
from jaxvib.study import Study

if TYPE_CHECKING:
    from jaxvib.evaluate import BatchEvaluator


@dataclass(frozen=True)
class StudyShapley:
    """Shapley effects of a study's MLRF and the provenance of the run that made them.

    ``n_failed`` evaluations were not usable (:func:`jaxvib.status.usable`), ``n_mixed``
    had status mixed (kept unless ``keep_mixed`` is False)."""

    result: ShapleyResult
    distributions: tuple[str, ...]
    correlated: bool
    study_hash: str
    seed: int
    rule_name: str
    rule_text: str
    n_failed: int
    n_mixed: int
    keep_mixed: bool
    target_halfwidth: float | None = None
    steps: tuple[tuple[int, float], ...] = ()  # (permutations, max half-width) at each size

    @property
    def converged(self) -> bool:
        """The target half-width reached (True where none was asked)."""
        t = self.target_halfwidth
        return t is None or self.result.max_halfwidth < t

    def to_frame(self):
        frame = self.result.to_frame()
        frame.insert(1, "distribution", list(self.distributions))
        return frame

    def notes(self) -> list[str]:
        """Inputs whose interval reaches zero or whose estimate is negative: a Shapley effect
        is >= 0 by definition, so there the estimate does not tell the effect from zero."""
        r = self.result
        out = []
        for name, eta, (lo, _) in zip(r.names, r.effects, r.ci, strict=True):
            if eta < 0:
                out.append(f"{name}: estimate {eta:.4f} < 0 (an effect is >= 0): noise at "
                           f"{r.n_permutations} permutations, not told from 0")  # fmt: skip
            elif lo <= 0:
                out.append(f"{name}: interval reaches 0: not told from 0 at "
                           f"{r.n_permutations} permutations")  # fmt: skip
        return out

    def metadata(self) -> dict[str, str]:
        r = self.result
        return {
            **study_provenance(self),
            "seed": str(self.seed),
            "correlated": str(self.correlated).lower(),
            "n_permutations": str(r.n_permutations),
            "n_permutations_dropped": str(r.n_permutations_dropped),
            "n_var": str(r.n_var),
            "n_var_dropped": str(r.n_var_dropped),
            "n_outer": str(r.n_outer),
            "n_inner": str(r.n_inner),
            "n_evaluations": str(r.n_evaluations),
            "n_failed": str(self.n_failed),
            "n_mixed": str(self.n_mixed),
            "keep_mixed": str(self.keep_mixed).lower(),
            "confidence": repr(r.confidence),
            "target_halfwidth": repr(self.target_halfwidth),
            "converged": str(self.converged).lower(),
            "variance_hz2": repr(r.variance),
            "estimator": "Shapley effects, Song-Nelson-Staum 2016 random permutations, "
            "Gaussian-copula conditional sampling, delta-method CI (Iooss-Prieur 2019)",
        }


def study_shapley(
    study: Study,
    *,
    n_permutations: int,
    n_var: int,
    n_outer: int = 1,
    n_inner: int = 3,
    confidence: float = DEFAULT_CONFIDENCE,
    keep_mixed: bool = True,
    target_halfwidth: float | None = None,
    max_permutations: int = 64000,
    evaluator: BatchEvaluator | None = None,
    progress: ProgressCallback | None = None,
) -> StudyShapley:
    """Shapley effects of a study's MLRF over its varied inputs and their Gaussian copula.

    The design's points are evaluated in one batch by ``evaluator`` (a
    `jaxvib.BatchEvaluator` of the study without gradients, built if None); an evaluation that
    is not usable counts as failed, which drops its permutation (or its variance draw).
    ``progress(phase, done, total)`` hears of the evaluations (:mod:`jaxvib.analysis.steps`).
    With ``target_halfwidth`` the permutations double up to ``max_permutations`` until every
    interval's half-width is below it (``steps`` the history, ``converged`` whether it was).
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    names = study.varied_names
    if len(names) < 2:
        raise ValueError(f"{study.source}: Shapley effects need >= 2 varied inputs")
    if target_halfwidth is not None and not target_halfwidth > 0:
        raise ValueError(f"target_halfwidth must be > 0; got {target_halfwidth}")
    rule = parse_rule(study.rule, get_model(study.model))
    if evaluator is None:
        from jaxvib.evaluate import BatchEvaluator

        evaluator = BatchEvaluator(study.replace(gradients=False))
    kw = {"n_outer": n_outer, "n_inner": n_inner, "progress": progress}
    design, status = _evaluated(study, evaluator, n_permutations, n_var, int(study.seed), **kw)
    steps = []
    while True:
        keep = usable(status, keep_mixed=keep_mixed)
        y = np.where(keep, design.y, np.nan)
        result = shapley_effects(design.design, y, confidence=confidence)
        steps.append((result.n_permutations, result.max_halfwidth))
        have = design.design.permutations.shape[0]
        if target_halfwidth is None or result.max_halfwidth < target_halfwidth:
            break
        if have >= max_permutations:
            break
        block_seed = int(np.random.SeedSequence([int(study.seed), have]).generate_state(1)[0])
        more, more_status = _evaluated(study, evaluator, min(have, max_permutations - have),
                                       2, block_seed, **kw)  # fmt: skip
        design, status = design.joined(more), np.concatenate([status, more_status[2:]])
    return StudyShapley(
        result=result,
        distributions=tuple(v.distribution for v in study.varied),
        correlated=study.correlation is not None,
        study_hash=study.content_hash(),
        seed=int(study.seed),
        rule_name=rule.name,
        rule_text=rule.text,
        n_failed=int(np.count_nonzero(~keep)),
        n_mixed=int(np.count_nonzero(np.asarray(status) == Status.MIXED)),
        keep_mixed=keep_mixed,
        target_halfwidth=target_halfwidth,
        steps=tuple(steps),
    )


@dataclass(frozen=True)
class _Evaluated:
    design: ShapleyDesign
    y: np.ndarray

    def joined(self, more: _Evaluated) -> _Evaluated:
        """This design with ``more``'s permutation blocks appended (its variance draws,
        the first ``more.design.n_var`` points, left out: the first design's estimate V)."""
        a, b = self.design, more.design
        points = np.concatenate([a.points, b.points[b.n_var :]])
        perms = np.concatenate([a.permutations, b.permutations])
        y = np.concatenate([self.y, more.y[b.n_var :]])
        return _Evaluated(replace(a, points=points, permutations=perms), y)


def _evaluated(study, evaluator, n_permutations, n_var, seed, *, n_outer, n_inner, progress):
    """(design with its MLRF values, status) of one block of permutations."""
    marginal = NatafTransform.from_inputs(study.varied, None)
    design = shapley_design(
        marginal.x_of_u,
        study.correlation,
        names=study.varied_names,
        n_permutations=n_permutations,
        n_var=n_var,
        n_outer=n_outer,
        n_inner=n_inner,
        seed=seed,
    )
    inputs = {name: design.points[:, i] for i, name in enumerate(study.varied_names)}
    out = evaluate_in_steps(evaluator, inputs, progress=progress)
    y = np.asarray(out["mlrf_hz"], dtype=np.float64)
    return _Evaluated(design, y), np.asarray(out["status"])
