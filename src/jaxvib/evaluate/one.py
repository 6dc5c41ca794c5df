"""The pure evaluator of ONE design: inputs -> (M, K) -> modes -> the MLRF rule's mode.

``make_evaluator`` returns ``evaluate_one(x, p) -> dict``; batching is ``jax.vmap`` at the
edge (:mod:`jaxvib.evaluate.batch`), one-design analysis is :mod:`jaxvib.evaluate.design`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp

from jaxvib.assemble import mass_stiffness
from jaxvib.mlrf import MlrfRule, select_mode
from jaxvib.modal import Modes, modes_from_matrices
from jaxvib.models import Model
from jaxvib.store.status import Status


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
    ``status`` (int8, see :class:`jaxvib.store.status.Status`); and, with ``gradients``,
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
            ~modes.ok,
            int(Status.SOLVE_FAILED),
            jnp.where(found, int(Status.OK), int(Status.NO_MODE)),
        ).astype(jnp.int8)
        good = status == int(Status.OK)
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
