"""Eager modal analysis of one design for the CLI and local sensitivities."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from jaxvib.assemble import mass_stiffness
from jaxvib.evaluate.one import make_evaluator
from jaxvib.mlrf import MlrfRule, bind, parse_rule
from jaxvib.modal import check_mass_matrix, mode_labels, modes_from_matrices
from jaxvib.models import Model
from jaxvib.store.status import Status


class UnstableDesignError(ValueError):
    """The design's K is not positive semi-definite, or its MLRF is not a positive frequency."""


@dataclass(frozen=True)
class DesignReport:
    """Eager modal analysis of one design, as numpy arrays and strings."""

    formulation: str
    rule: str
    frequencies_hz: np.ndarray  # (n,)
    labels: list[str]
    dof_shares: np.ndarray  # (n_dof, n)
    body_shares: np.ndarray  # (n_body, n)
    shapes: np.ndarray  # (n_dof, n) M-normalised
    mlrf_hz: float
    mlrf_mode: int  # 0-based
    gradient: dict[str, float]  # d mlrf_hz / d p, Hz per SI unit (empty if not asked)

    @property
    def mlrf_label(self) -> str:
        return self.labels[self.mlrf_mode]


def analyse(
    model: Model,
    params: Mapping[str, float],
    *,
    formulation: str,
    rule: str | MlrfRule,
    nominal: Mapping[str, float] | None = None,
    gradient: bool = False,
) -> DesignReport:
    """Modes and MLRF of one design, checked: a non-PD mass matrix raises a clear error.

    ``nominal`` is the design a ``mac`` rule tracks from (default: the model's reference set).
    ``gradient=True`` adds d mlrf / d p for every parameter.
    """
    p = {k: jnp.asarray(float(v), dtype=jnp.float64) for k, v in params.items()}
    if isinstance(rule, str):
        rule = parse_rule(rule, model)
    nominal = nominal if nominal is not None else model.reference_parameters().values
    rule = bind(rule, model, nominal, formulation=formulation)
    inputs = {name: {name: 0.0} for name in p} if gradient else {}
    evaluate = make_evaluator(
        model,
        formulation=formulation,
        rule=rule,
        n_frequencies=model.n_dof,
        inputs=inputs,
        gradients=gradient,
    )

    @jax.jit
    def everything(x, p):
        m, k = mass_stiffness(model, p, formulation=formulation)
        return m, modes_from_matrices(model, p, m, k, formulation=formulation), evaluate(x, p)

    m, modes, out = everything({name: p[name] for name in inputs}, p)
    check_mass_matrix(m, where=f"{model.name} ({formulation}) mass matrix")
    if int(out["status"]) == Status.UNSTABLE:
        raise UnstableDesignError(
            f"{model.name} ({formulation}): the design is not physically valid: K is not positive"
            " semi-definite within round-off or the selected frequency is not resolved above "
            f"zero (eigenvalues {float(modes.eigenvalues[0]):.6g} .. "
            f"{float(modes.eigenvalues[-1]):.6g} rad^2/s^2); check for extreme parameter values"
        )
    if int(out["status"]) == Status.NO_MODE:
        raise ValueError(f"no mode of this design satisfies the MLRF rule {rule.text!r}")
    return DesignReport(
        formulation=formulation,
        rule=rule.text,
        frequencies_hz=np.asarray(modes.frequencies_hz),
        labels=mode_labels(model, modes),
        dof_shares=np.asarray(modes.dof_shares),
        body_shares=np.asarray(modes.body_shares),
        shapes=np.asarray(modes.shapes),
        mlrf_hz=float(out["mlrf_hz"]),
        mlrf_mode=int(out["mlrf_mode"]),
        gradient={n: float(g) for n, g in out.get("grad", {}).items()},
    )
