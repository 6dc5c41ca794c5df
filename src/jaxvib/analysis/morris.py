"""Morris screening of a study's MLRF: trajectories from
:func:`jaxvib.estimators.morris.morris_trajectories` through each input's quantile, evaluated in
one batch with gradients, and the estimator's mu, mu*, sigma beside the exact-gradient
counterparts at the same points (:func:`jaxvib.estimators.morris.gradient_agreement`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from jaxvib.analysis.provenance import study_provenance
from jaxvib.analysis.steps import ProgressCallback, evaluate_in_steps
from jaxvib.core.mlrf import parse_rule
from jaxvib.estimators.morris import (
    DEFAULT_BOOT,
    DEFAULT_CONFIDENCE,
    DEFAULT_LEVELS,
    DEFAULT_MAPPING,
    GradientAgreement,
    MorrisResult,
    gradient_agreement,
    morris_indices,
    morris_trajectories,
    quantile_slope,
    unit_to_quantile,
)
from jaxvib.jaxsetup import configure
from jaxvib.models import get_model
from jaxvib.status import Status, usable
from jaxvib.study import Study

if TYPE_CHECKING:
    from jaxvib.evaluate import BatchEvaluator


@dataclass(frozen=True)
class StudyMorris:
    """Morris screening of a study's MLRF, its agreement with the exact gradients at the same
    points, and the provenance."""

    morris: MorrisResult
    agreement: GradientAgreement
    distributions: tuple[str, ...]
    study_hash: str
    seed: int
    rule_name: str
    rule_text: str
    n_evaluations: int
    n_failed: int
    n_mixed: int
    keep_mixed: bool
    n_flagged_cluster: int
    mapping: str = DEFAULT_MAPPING
    step_x: np.ndarray | None = None  # (d, 2) smallest, largest |step| of each input, its units

    def to_frame(self):
        frame = self.morris.to_frame()
        agree = self.agreement.to_frame().drop(columns=["parameter", "mu_star"])
        frame.insert(1, "distribution", list(self.distributions))
        if self.step_x is not None:
            frame.insert(2, "step_lo", self.step_x[:, 0])
            frame.insert(3, "step_hi", self.step_x[:, 1])
        return frame.join(agree)

    def metadata(self) -> dict[str, str]:
        m = self.morris
        return {
            **study_provenance(self),
            "seed": str(self.seed),
            "levels": str(m.levels),
            "mapping": self.mapping,
            "delta": repr(m.delta),
            "n_trajectories": str(m.n_trajectories),
            "n_dropped": str(m.n_dropped),
            "n_evaluations": str(self.n_evaluations),
            "n_failed": str(self.n_failed),
            "n_mixed": str(self.n_mixed),
            "keep_mixed": str(self.keep_mixed).lower(),
            "n_flagged_cluster": str(self.n_flagged_cluster),
            "n_gradient_points": str(self.agreement.n_points),
            "spearman_mu_star_dgsm": repr(self.agreement.spearman_mu_star_dgsm),
            "n_boot": str(m.n_boot),
            "confidence": repr(m.confidence),
            "estimator": "Morris 1991 trajectories, mu* Campolongo et al. 2007; gradients in "
            "u = the design's unit coordinate",
        }


def study_morris(
    study: Study,
    *,
    r: int,
    levels: int = DEFAULT_LEVELS,
    n_boot: int = DEFAULT_BOOT,
    confidence: float = DEFAULT_CONFIDENCE,
    keep_mixed: bool = True,
    mapping: str = DEFAULT_MAPPING,
    evaluator: BatchEvaluator | None = None,
    progress: ProgressCallback | None = None,
) -> StudyMorris:
    """Morris screening of a study's MLRF over its varied inputs (independent inputs: the
    one-at-a-time steps assume them) and the comparison with the exact gradients.

    ``evaluator``: a `jaxvib.BatchEvaluator` of the study with gradients on (built if None).
    A trajectory with a design that is not usable is dropped; gradients enter only at usable
    points whose selected eigenvalue is simple (``mlrf_cluster <= 1``: no gradient exists at
    a repeated one). ``progress(phase, done, total)`` hears of the trajectories evaluated
    (:mod:`jaxvib.analysis.steps`). ``mapping``: "grid" (levels at the bounds, the standard
    design; bounded inputs only) or "centred-quantile" (:mod:`jaxvib.estimators.morris`).
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    if not study.independent:
        raise ValueError(
            f"{study.source}: Morris's one-at-a-time steps assume independent inputs and this "
            "study's [correlation] block correlates them; use `jaxvib shapley`"
        )
    names = study.varied_names
    d = len(names)
    if d < 2:
        raise ValueError(f"{study.source}: Morris screening needs >= 2 varied inputs")
    _check_grid_inputs(study, mapping)
    rule = parse_rule(study.rule, get_model(study.model))
    traj = morris_trajectories(d, r, levels=levels, seed=int(study.seed))
    q = unit_to_quantile(traj.reshape(-1, d), levels, mapping)
    x = np.column_stack([vp.ppf(q[:, i]) for i, vp in enumerate(study.varied)])
    if evaluator is None:
        from jaxvib.evaluate import BatchEvaluator

        evaluator = BatchEvaluator(study.replace(gradients=True))
    out = evaluate_in_steps(
        evaluator, {name: x[:, i] for i, name in enumerate(names)}, progress=progress,
        per_unit=d + 1,
    )  # fmt: skip
    keep = usable(out["status"], keep_mixed=keep_mixed)
    y = np.where(keep, out["mlrf_hz"], np.nan).reshape(r, d + 1)
    morris = morris_indices(
        traj,
        y,
        levels=levels,
        names=names,
        n_boot=n_boot,
        confidence=confidence,
        seed=int(study.seed),
    )
    cluster = np.asarray(out.get("mlrf_cluster", np.ones(keep.size))) > 1
    density = np.column_stack([vp.dist.pdf(x[:, i]) for i, vp in enumerate(study.varied)])
    grad_x = out.gradient_of(names)
    grad_u = grad_x * quantile_slope(levels, mapping) / density
    grad_u[~keep | cluster] = np.nan
    return StudyMorris(
        morris=morris,
        agreement=gradient_agreement(morris, grad_u),
        distributions=tuple(v.distribution for v in study.varied),
        study_hash=study.content_hash(),
        seed=int(study.seed),
        rule_name=rule.name,
        rule_text=rule.text,
        n_evaluations=int(x.shape[0]),
        n_failed=int(np.count_nonzero(~keep)),
        n_mixed=int(np.count_nonzero(np.asarray(out["status"]) == Status.MIXED)),
        keep_mixed=keep_mixed,
        n_flagged_cluster=int(np.count_nonzero(keep & cluster)),
        mapping=mapping,
        step_x=step_in_inputs(traj, x.reshape(r, d + 1, d)),
    )


def _check_grid_inputs(study: Study, mapping: str) -> None:
    """The standard grid puts levels at each input's bounds: refuse an unbounded input."""
    quantile_slope(2, mapping)  # a bad mapping name fails here
    if mapping != "grid":
        return
    open_ = [f"{v.name} ({v.distribution})" for v in study.varied
             if not all(np.isfinite(v.support()))]  # fmt: skip
    if open_:
        raise ValueError(
            f"{study.source}: the standard Morris grid puts levels at each input's bounds and "
            f"{', '.join(open_)} is unbounded; use the centred-quantile mapping"
        )


def step_in_inputs(traj: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(d, 2): the smallest and largest |x(after) - x(before)| of each input's steps, in its
    own units (one value on the grid for a uniform input: Delta (high - low))."""
    d = traj.shape[-1]
    moved = np.argmax(np.abs(np.diff(traj, axis=1)), axis=2)  # (r, d) input of each step
    dx = np.abs(np.diff(x, axis=1))  # (r, d, d)
    size = np.take_along_axis(dx, moved[..., None], axis=2)[..., 0]
    out = np.empty((d, 2))
    for i in range(d):
        s = size[moved == i]
        out[i] = (s.min(), s.max())
    return out
