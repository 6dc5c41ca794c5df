"""Shapley effects of a study's MLRF: the study's Gaussian copula drawn by
:func:`jaxvib.estimators.shapley.shapley_design`, evaluated in one batch, and estimated by
:func:`jaxvib.estimators.shapley.shapley_effects`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from jaxvib.analysis.reliability_transform import NatafTransform
from jaxvib.analysis.steps import ProgressCallback, evaluate_in_steps
from jaxvib.core.mlrf import parse_rule
from jaxvib.estimators.shapley import (
    DEFAULT_CONFIDENCE,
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

    def to_frame(self):
        frame = self.result.to_frame()
        frame.insert(1, "distribution", list(self.distributions))
        return frame

    def metadata(self) -> dict[str, str]:
        r = self.result
        return {
            "study_hash": self.study_hash,
            "rule_name": self.rule_name,
            "rule": self.rule_text,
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
    evaluator: BatchEvaluator | None = None,
    progress: ProgressCallback | None = None,
) -> StudyShapley:
    """Shapley effects of a study's MLRF over its varied inputs and their Gaussian copula.

    The design's points are evaluated in one batch by ``evaluator`` (a
    `jaxvib.BatchEvaluator` of the study without gradients, built if None); an evaluation that
    is not usable counts as failed, which drops its permutation (or its variance draw).
    ``progress(phase, done, total)`` hears of the evaluations (:mod:`jaxvib.analysis.steps`).
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    names = study.varied_names
    if len(names) < 2:
        raise ValueError(f"{study.source}: Shapley effects need >= 2 varied inputs")
    rule = parse_rule(study.rule, get_model(study.model))
    corr = study.correlation
    # with no correlation the transform is the marginal map z -> F^-1(Phi(z)) of each input
    marginal = NatafTransform.from_inputs(study.varied, None)
    design = shapley_design(
        marginal.x_of_u,
        corr,
        names=names,
        n_permutations=n_permutations,
        n_var=n_var,
        n_outer=n_outer,
        n_inner=n_inner,
        seed=int(study.seed),
    )
    if evaluator is None:
        from jaxvib.evaluate import BatchEvaluator

        evaluator = BatchEvaluator(study.replace(gradients=False))
    out = evaluate_in_steps(
        evaluator, {name: design.points[:, i] for i, name in enumerate(names)}, progress=progress
    )
    keep = usable(out["status"], keep_mixed=keep_mixed)
    y = np.where(keep, out["mlrf_hz"], np.nan)
    result = shapley_effects(design, y, confidence=confidence)
    return StudyShapley(
        result=result,
        distributions=tuple(v.distribution for v in study.varied),
        correlated=corr is not None,
        study_hash=study.content_hash(),
        seed=int(study.seed),
        rule_name=rule.name,
        rule_text=rule.text,
        n_failed=int(np.count_nonzero(~keep)),
        n_mixed=int(np.count_nonzero(np.asarray(out["status"]) == Status.MIXED)),
        keep_mixed=keep_mixed,
    )
