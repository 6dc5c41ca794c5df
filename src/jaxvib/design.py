"""One design in, its modes and MLRF out: the pure evaluator the engine batches, and an eager
report for the CLI and for local sensitivities."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from jaxvib.assemble import mass_stiffness
from jaxvib.mlrf import MlrfRule, bind, parse_rule, select_mode
from jaxvib.modal import Modes, check_mass_matrix, mode_labels, modes_from_matrices
from jaxvib.models import Model

# status codes of one evaluated design (stored in the engine's ``status`` column)
STATUS_OK = 0
STATUS_SOLVE_FAILED = 1  # M not positive definite or a non-finite eigenvalue
STATUS_NO_MODE = 2  # no mode satisfies the MLRF rule
STATUS_NAMES = {STATUS_OK: "ok", STATUS_SOLVE_FAILED: "solve_failed", STATUS_NO_MODE: "no_mode"}


def apply_inputs(inputs: Mapping[str, Mapping[str, float]], x: Mapping, p: Mapping) -> dict:
    """The full parameter mapping of one design: each input sets its targets to x + offset."""
    full = dict(p)
    for name, offsets in inputs.items():
        for target, offset in offsets.items():
            full[target] = x[name] + offset
    return full


def make_evaluator(
    model: Model,
    *,
    formulation: str,
    rule: MlrfRule,
    n_frequencies: int = 6,
    inputs: Mapping[str, Mapping[str, float]] | None = None,
    gradients: bool = False,
) -> Callable[[Mapping, Mapping], dict]:
    """``evaluate_one(x, p) -> dict`` for ONE design; pure, jit- and vmap-able.

    ``p`` maps every model parameter to a scalar (SI units); ``x`` maps each input name of
    ``inputs`` to a scalar. ``inputs[name]`` maps each parameter the input sets to an offset:
    target = x[name] + offset. ``{"K_S": {"K_SM": 0, "K_SB": 0}}`` ties two springs to one
    input; ``{"zeta_fp": {"zeta_fp": 0, "zeta_fpB": 0, "zeta_fpF": 0.86}}`` moves a block with
    its mounts. Default: no inputs. Batch over ``x`` with ``jax.vmap(evaluate_one,
    in_axes=(0, None))``.

    Output: ``frequencies_hz`` (n_frequencies,) lowest natural frequencies; ``mlrf_hz``;
    ``mlrf_mode`` (0-based index); ``mlrf_top_dofs`` (2,) and ``mlrf_top_shares`` (2,), the
    selected mode's two largest DOF energy shares, which name it (``modal.label_from_top``);
    ``status`` (int8, see STATUS_*); and, with ``gradients``,
    ``grad`` = {input: d mlrf_hz / d input} in Hz per SI unit (a tied input's derivative is the
    sum over its targets). A failed design's numbers are NaN and its status says why.
    """
    model.check_formulation(formulation)
    if rule.kind == "mac" and rule.reference is None:
        raise ValueError(f"rule {rule.text!r} must be bound to a nominal design first (bind)")
    targets = {name: dict(t) for name, t in (inputs or {}).items()}
    n_freq = int(n_frequencies)

    def mlrf_and_aux(x: Mapping, p: Mapping):
        full = apply_inputs(targets, x, p)
        m, k = mass_stiffness(model, full, formulation=formulation)
        modes: Modes = modes_from_matrices(model, full, m, k, formulation=formulation)
        index, found = select_mode(rule, modes, m)
        return modes.frequencies_hz[index], (modes, index, found)

    def evaluate_one(x: Mapping, p: Mapping) -> dict:
        if gradients:
            (mlrf, (modes, index, found)), grad = jax.value_and_grad(mlrf_and_aux, has_aux=True)(
                x, p
            )
        else:
            mlrf, (modes, index, found) = mlrf_and_aux(x, p)
        status = jnp.where(
            ~modes.ok, STATUS_SOLVE_FAILED, jnp.where(found, STATUS_OK, STATUS_NO_MODE)
        ).astype(jnp.int8)
        good = status == STATUS_OK
        top_shares, top_dofs = jax.lax.top_k(modes.dof_shares[:, index], 2)
        out = {
            "frequencies_hz": jnp.where(modes.ok, modes.frequencies_hz[:n_freq], jnp.nan),
            "mlrf_hz": jnp.where(good, mlrf, jnp.nan),
            "mlrf_mode": index,
            "mlrf_top_dofs": top_dofs.astype(jnp.int32),
            "mlrf_top_shares": top_shares,
            "status": status,
        }
        if gradients:
            out["grad"] = {n: jnp.where(good, g, jnp.nan) for n, g in grad.items()}
        return out

    return evaluate_one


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
    if int(out["status"]) == STATUS_NO_MODE:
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
