"""Eager modal analysis of one design for the CLI and local sensitivities.

:func:`analyse` runs the cached compiled evaluator (:func:`jaxvib.evaluate.compiled_batch`)
on a batch of one, so repeated calls with the same (model, formulation, rule, gradient) do not
recompile.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from jaxvib.core.mlrf import MlrfRule, parse_rule
from jaxvib.core.modal import CLUSTER_RTOL, check_mass_matrix, mode_labels
from jaxvib.evaluate.cache import compiled_batch
from jaxvib.evaluate.cluster import ClusterDerivatives, cluster_derivatives
from jaxvib.jaxsetup import configure
from jaxvib.models import Model
from jaxvib.status import USABLE, Status


class UnstableDesignError(ValueError):
    """The design's K is not positive semi-definite, or its MLRF is not a positive frequency."""


@dataclass(frozen=True)
class DesignReport:
    """Eager modal analysis of one design, as numpy arrays and strings.

    ``gradient`` is d mlrf_hz / d p (Hz per SI unit; empty if not asked). Where the selected
    eigenvalue is repeated (``cluster`` is not None, ``cluster.size > 1``) it has no gradient:
    ``gradient`` then holds the cluster-mean gradient (as the batch evaluator does) and
    ``cluster`` the one-sided directional derivatives.
    """

    formulation: str
    rule: str  # the resolved rule text
    rule_name: str  # the preset name, or the rule text
    frequencies_hz: np.ndarray  # (n,)
    labels: list[str]
    dof_shares: np.ndarray  # (n_dof, n)
    body_shares: np.ndarray  # (n_body, n)
    shapes: np.ndarray  # (n_dof, n) M-normalised
    mlrf_hz: float
    mlrf_mode: int  # 0-based
    gradient: dict[str, float]
    status: str = "ok"  # a Status label: ok, mixed (no dominant mode) or ambiguous (mac rules)
    frame_share: float = float("nan")
    gap: float = float("nan")
    cluster_size: int = 1
    mac: float = float("nan")
    mac_margin: float = float("nan")
    dominance: float = float("nan")  # a compliance rule's fraction for the selected mode
    runner_up_hz: float = float("nan")  # ... and the largest other contributor's frequency
    runner_up_share: float = float("nan")  # ... and fraction
    participation: float = float("nan")  # ... and the mode's energy share in the rule's DOF
    cluster: ClusterDerivatives | None = None

    @property
    def mlrf_label(self) -> str:
        return self.labels[self.mlrf_mode]

    @property
    def clustered(self) -> bool:
        return self.cluster_size > 1


def analyse(
    model: Model,
    params: Mapping[str, float],
    *,
    formulation: str | None = None,
    rule: str | MlrfRule | None = None,
    nominal: Mapping[str, float] | None = None,
    gradient: bool = False,
) -> DesignReport:
    """Modes and MLRF of one design, checked: a non-PD mass matrix raises
    :class:`~jaxvib.core.modal.NotPositiveDefiniteError`, an unstable design
    :class:`UnstableDesignError`, a rule no mode satisfies ``ValueError``.

    ``formulation`` and ``rule`` default to the model's (``model.default_formulation``,
    ``model.default_preset``). ``nominal`` is the design a ``mac`` rule tracks from (default:
    the model's reference set).
    ``gradient=True`` adds d mlrf / d p for every parameter (see :class:`DesignReport`).
    """
    configure()
    formulation = formulation or model.default_formulation
    rule = model.default_preset if rule is None else rule
    if isinstance(rule, str):
        rule = parse_rule(rule, model)
    nominal = nominal if nominal is not None else model.reference_parameters().values
    values = {k: float(v) for k, v in params.items()}
    evaluate = compiled_batch(
        model,
        formulation=formulation,
        rule=rule,
        inputs={name: {name: 0.0} for name in values},
        n_frequencies=model.n_dof,
        gradients=gradient,
        nominal=nominal,
        details=True,
    )
    out = evaluate({k: np.array([v]) for k, v in values.items()}, values)
    status = _checked_status(out, model, formulation, rule)
    index = int(np.asarray(out["mlrf_mode"])[0]) if status in USABLE else -1
    if index < 0:  # ambiguous: report the host's best match, flagged
        index = _best_guess(evaluate, values)
    grad, cluster = {}, None
    if gradient:
        grad, cluster = _gradient(out, evaluate, values, index)
    return _report(model, out, formulation, rule, status, index, grad, cluster)


def _checked_status(out, model: Model, formulation: str, rule: MlrfRule) -> Status:
    """The design's status; a non-PD mass matrix, an unstable design or no mode that
    satisfies the rule raises (see :func:`analyse`)."""
    status = Status(int(out["status"][0]))
    if status == Status.MASS_NOT_PD:  # the batch's verdict; the check names the numbers
        check_mass_matrix(
            out.mass[0],
            where=f"{model.name} ({formulation}) mass matrix",
            diagonal=formulation in model.diagonal_mass,
        )
    lam = np.asarray(out.modes.eigenvalues[0])
    if status == Status.UNSTABLE:
        raise UnstableDesignError(
            f"{model.name} ({formulation}): the design is not physically valid: K is not positive"
            " semi-definite within round-off or the selected frequency is not resolved above "
            f"zero (eigenvalues {lam[0]:.6g} .. {lam[-1]:.6g} rad^2/s^2); check for extreme "
            "parameter values"
        )
    if status == Status.NO_MODE:
        raise ValueError(f"no mode of this design satisfies the MLRF rule {rule.text!r}")
    return status


def _gradient(out, evaluate, values, index: int) -> tuple[dict, ClusterDerivatives | None]:
    """d mlrf / d p, and at a repeated selected eigenvalue the cluster's directional
    derivatives with the cluster-mean gradient zeroed to their round-off."""
    grad = dict(zip(out.gradient_names, out.gradient[0].tolist(), strict=True))
    if int(out["mlrf_cluster"][0]) <= 1:
        return grad, None
    modes = out.modes
    freqs = np.asarray(modes.frequencies_hz[0])
    lam = np.asarray(modes.eigenvalues[0])
    members = np.abs(freqs - freqs[index]) / abs(freqs[index]) <= CLUSTER_RTOL
    dmass, dstiffness = evaluate.matrix_derivatives(values, values)
    m = np.asarray(out.mass[0])

    def pick(shapes):
        return evaluate.select(lam, shapes, m, values)

    cluster = cluster_derivatives(
        freqs, lam, np.asarray(modes.shapes[0]), members, index, dmass, dstiffness, pick
    )
    # the cluster mean's gradient, to the same round-off as its directional derivatives
    grad = {n: 0.0 if abs(g) <= cluster.roundoff[n] else g for n, g in grad.items()}
    return grad, cluster


def _report(model, out, formulation, rule, status, index, grad, cluster) -> DesignReport:
    """The :class:`DesignReport` of the batch of one ``out``, its selected mode ``index``."""
    modes = out.modes
    freqs = np.asarray(modes.frequencies_hz[0])
    one = {k: modes._asdict()[k][0] for k in ("dof_shares", "body_shares", "shapes")}
    labels = mode_labels(model, type(modes)(**{k: v[0] for k, v in modes._asdict().items()}))
    return DesignReport(
        formulation=formulation,
        rule=rule.text,
        rule_name=rule.name,
        frequencies_hz=freqs,
        labels=labels,
        dof_shares=np.asarray(one["dof_shares"]),
        body_shares=np.asarray(one["body_shares"]),
        shapes=np.asarray(one["shapes"]),
        mlrf_hz=float(freqs[index]),
        mlrf_mode=index,
        gradient=grad,
        status=status.label,
        frame_share=float(out["mlrf_frame_share"][0]),
        gap=float(out["mlrf_gap"][0]),
        cluster_size=int(out["mlrf_cluster"][0]),
        mac=float(out["mlrf_mac"][0]),
        mac_margin=float(out["mlrf_mac_margin"][0]),
        dominance=float(out["mlrf_dominance"][0]),
        runner_up_hz=float(out["mlrf_runner_up_hz"][0]),
        runner_up_share=float(out["mlrf_runner_up_share"][0]),
        participation=float(out["mlrf_participation"][0]),
        cluster=cluster,
    )


def _best_guess(evaluate, values) -> int:
    """The tracked mode index of an ambiguous design (the evaluator's raw choice)."""
    raw = evaluate.program(
        {k: np.array([v]) for k, v in values.items()},
        {k: np.float64(v) for k, v in values.items()},
        np.array([-1], dtype=np.int32),
    )
    return int(np.asarray(raw["mlrf_mode"])[0])
