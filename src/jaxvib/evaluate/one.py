"""The pure evaluator of ONE design: inputs -> (M, K) -> modes -> the MLRF rule's mode.

This is the one place the assemble -> solve -> select path is written: the batch evaluator
(:mod:`jaxvib.evaluate.batch`), the cached compiled batches (:mod:`jaxvib.evaluate.cache`) and
the one-design report (:func:`jaxvib.evaluate.analyse`) all call :func:`make_evaluator`.

Diagnostics of the selected mode (all per design):

``mlrf_frame_share``
    the share of its kinetic energy in the frame bodies' own terms: ``model.kinetic_terms`` of
    ``model.frame_bodies`` over the sum of all bodies' (each frame body's own mass and
    inertias). It is not the energy share of the frame's DOFs, which also move the inertia of
    the bodies that ride on the frame: those terms count as their own bodies' energy
    (docs/mlrf.md, "Columns").
``mlrf_gap``
    relative frequency gap to the nearest other mode, min_j |f_j - f_sel| / f_sel.
``mlrf_cluster``
    how many modes (itself included) lie within ``CLUSTER_RTOL`` of it; 1 = simple. Where it
    is > 1 the selected eigenvalue is (numerically) repeated and has no gradient: the gradient
    output is then that of the cluster's mean frequency, which is smooth (see
    :mod:`jaxvib.evaluate.cluster` for the directional derivatives of one design).
``mlrf_mac``, ``mlrf_mac_margin``
    tracking confidence of a ``mac`` rule (:func:`jaxvib.core.selection.select_mode`); NaN
    otherwise.
``mlrf_dominance``, ``mlrf_runner_up_hz``, ``mlrf_runner_up_share``
    a ``compliance`` rule's confidence: the selected mode's fraction of the DOF's static
    compliance, and the frequency and fraction of the largest other contributor; NaN otherwise.
``mlrf_participation``
    a ``compliance`` rule's selected mode's kinetic-energy share in the rule's DOF (the
    mode's "pitch participation" under ``longitudinal``); NaN otherwise.

Status (:class:`jaxvib.status.Status`), in this order: ``MASS_NOT_PD`` when M is not
positive definite beyond round-off (:func:`jaxvib.core.modal.mass_resolved`, the same verdict the
one-design report gives); ``SOLVE_FAILED`` for another non-finite solve; ``UNSTABLE`` when some
eigenvalue of (K, M) is not resolved above zero, ``<= tol * lambda_max`` with ``tol =
modal.roundoff_tolerance(n)`` (the backward error of a Cholesky-reduced symmetric eigensolve is
a modest multiple of n eps ||A||: such a frequency is round-off, and both models are held by
springs, so a zero or negative one means K is not positive definite in float64); ``NO_MODE``
when the rule finds no mode; ``AMBIGUOUS`` for a ``mac`` match below
:data:`jaxvib.core.mlrf.TRACK_MAC_MIN` / :data:`jaxvib.core.mlrf.TRACK_MARGIN_MIN`; ``MIXED`` for a
``compliance`` choice whose lead over the runner-up is at or below the rule's threshold or whose
participation is below the rule's minimum (:mod:`jaxvib.core.mlrf`; its numbers stand).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp

from jaxvib.core.mlrf import MlrfRule
from jaxvib.core.modal import CLUSTER_RTOL, mass_resolved, roundoff_tolerance
from jaxvib.core.selection import solve_and_select
from jaxvib.jaxsetup import configure
from jaxvib.models import Model, apply_inputs
from jaxvib.status import Status

# Statuses whose row carries the selected mode's numbers (frequency, gradient, confidence).
_NUMBERED = (Status.OK, Status.MIXED, Status.AMBIGUOUS)


def make_evaluator(
    model: Model,
    *,
    formulation: str,
    rule: MlrfRule,
    n_frequencies: int = 6,
    inputs: Mapping[str, Mapping[str, float]] | None = None,
    gradients: bool = False,
    details: bool = False,
) -> Callable[..., dict]:
    """``evaluate_one(x, p, force=-1) -> dict`` for ONE design; pure, jit- and vmap-able.

    ``p`` maps every model parameter to a scalar (SI units); ``x`` maps each input name of
    ``inputs`` to a scalar. ``inputs[name]`` maps each parameter the input sets to an offset:
    target = x[name] + offset. ``{"k": {"k_left": 0, "k_right": 0}}`` ties two springs to one
    input. Default: no inputs. Batch over ``x`` with ``jax.vmap(evaluate_one, in_axes=(0,
    None))``. ``force`` >= 0 overrides the rule's choice with that mode index (the host's
    assignment or continuation fallback of a ``mac`` rule uses it).

    Output: ``frequencies_hz`` (n_frequencies,); ``mlrf_hz``; ``mlrf_mode`` (0-based);
    ``mlrf_top_dofs``/``mlrf_top_shares`` (2,), the selected mode's two largest DOF energy
    shares (they name it: ``modal.label_from_top``); ``status`` (int8); the diagnostics of the
    module doc; for mac rules ``track_scores`` (the reference-cluster x mode summed-MAC
    matrix) and ``track_injective``; with ``gradients``, ``grad`` = {input: d mlrf_hz / d
    input} in Hz per SI unit (the cluster-mean gradient where ``mlrf_cluster > 1``).
    ``mlrf_hz`` and ``grad`` are NaN unless status is ok, mixed or ambiguous (an ambiguous row
    carries the compiled match's numbers, for the host's tracking to confirm or replace).
    ``details=True`` adds ``modes`` (the :class:`~jaxvib.core.modal.Modes`) and ``mass`` (M). A
    failed design's numbers are NaN.
    """
    configure()
    model.check_formulation(formulation)
    if rule.kind == "mac" and rule.reference is None:
        raise ValueError(f"rule {rule.text!r} must be bound to a nominal design first (bind)")
    targets = {name: dict(t) for name, t in (inputs or {}).items()}
    n_freq = int(n_frequencies)
    frame = jnp.asarray([float(b in model.frame_bodies) for b in model.bodies])
    tol = roundoff_tolerance(model.n_dof)
    # share rules read every mode's shares to choose, one-design reports output them all
    lean = rule.kind != "share" and not details
    tracked = rule.kind == "mac"
    diagonal = formulation in model.diagonal_mass

    def solve(x: Mapping, p: Mapping, force):
        full = apply_inputs(targets, x, p)
        m, _, modes, sel = solve_and_select(
            model, full, rule, formulation=formulation, shares=not lean
        )
        forced = force >= 0
        index = jnp.where(forced, force, sel.index).astype(jnp.int32)
        found = jnp.where(forced, modes.ok, sel.found)
        f = jax.lax.stop_gradient(modes.frequencies_hz)
        rel = jnp.abs(f - f[index]) / jnp.abs(f[index])
        in_cluster = rel <= CLUSTER_RTOL
        # the gradient target: the selected frequency, or the cluster mean where repeated
        weights = in_cluster / jnp.sum(in_cluster)
        return modes, m, index, found, sel, rel, in_cluster, weights

    def energy_gradient(x: Mapping, p: Mapping, modes, weights) -> dict:
        """d (weights @ f) / d x from the energies at the fixed M-normalised modes.

        d lambda_i = x_i^T (dK - lambda_i dM) x_i (the rule of ``modal.generalized_eigh``).
        The energies are quadratic forms (eq. 1, 2: no linear or constant terms), so
        x^T K x = 2 V(x) and x^T M x = 2 T(x) exactly, and the gradient is that of
        sum_i c_i (2 V(x_i; theta) - 2 lambda_i T(x_i; theta)) with c_i = weights_i d f_i /
        d lambda_i = weights_i / (4 pi sqrt(lambda_i)): one reverse pass through the energies
        at the n_dof mode shapes, not through the Hessian assembly and the solve (nor through
        second derivatives of the energies along each mode, a larger program to compile).
        """
        lam = jax.lax.stop_gradient(modes.eigenvalues)
        shapes = jax.lax.stop_gradient(modes.shapes)
        c = weights / (4.0 * jnp.pi * jnp.sqrt(jnp.abs(lam)))

        def weighted(xx):
            full = apply_inputs(targets, xx, p)
            kq = jax.vmap(lambda q: 2.0 * model.potential(q, full), in_axes=1)(shapes)
            mq = jax.vmap(
                lambda q: 2.0 * jnp.sum(model.kinetic_terms(q, full, formulation)), in_axes=1
            )(shapes)
            return jnp.sum(c * (kq - lam * mq))

        return jax.grad(weighted)(x)

    def status_of(modes, mass_ok, found, sel, force):
        lam = modes.eigenvalues
        resolved = jnp.all(lam > tol * jnp.max(jnp.abs(lam)))
        ladder = (
            (~mass_ok, Status.MASS_NOT_PD),
            (~modes.ok, Status.SOLVE_FAILED),
            (~resolved, Status.UNSTABLE),
            (~found, Status.NO_MODE),
            (sel.ambiguous & (force < 0), Status.AMBIGUOUS),
            (sel.mixed, Status.MIXED),
        )
        status = jnp.int8(int(Status.OK))
        for condition, code in reversed(ladder):  # the first true condition wins
            status = jnp.where(condition, jnp.int8(int(code)), status)
        return status

    def evaluate_one(x: Mapping, p: Mapping, force=-1) -> dict:
        force = jnp.asarray(force, dtype=jnp.int32)
        modes, m, index, found, sel, rel, in_cluster, weights = solve(x, p, force)
        if gradients:
            grad = energy_gradient(x, p, modes, weights)
        lam = modes.eigenvalues
        mass_ok = mass_resolved(m, diagonal)
        status = status_of(modes, mass_ok, found, sel, force)
        # MIXED rows keep their numbers (statistics use them by default); an AMBIGUOUS row keeps
        # the compiled match's, for the host's tracking (evaluate.cache) to confirm or replace
        good = jnp.isin(status, jnp.asarray([int(s) for s in _NUMBERED], dtype=jnp.int8))
        if lean:  # only the selected mode's shares: nothing else reads the others
            col = modes.shapes[:, index]
            dof_column = col * (m @ col)
            energy = model.kinetic_terms(col, apply_inputs(targets, x, p), formulation)
            body_column = energy / jnp.sum(energy)
        else:
            dof_column, body_column = modes.dof_shares[:, index], modes.body_shares[:, index]
        top_shares, top_dofs = jax.lax.top_k(dof_column, 2)
        gap = jnp.min(jnp.where(jnp.arange(lam.shape[0]) == index, jnp.inf, rel))
        f = modes.frequencies_hz
        solved = modes.ok & mass_ok
        out = {
            "frequencies_hz": jnp.where(solved, f[:n_freq], jnp.nan),
            "mlrf_hz": jnp.where(good, f[index], jnp.nan),
            "mlrf_mode": index,
            "mlrf_top_dofs": top_dofs.astype(jnp.int32),
            "mlrf_top_shares": top_shares,
            "mlrf_frame_share": jnp.where(solved, frame @ body_column, jnp.nan),
            "mlrf_gap": jnp.where(solved, gap, jnp.nan),
            "mlrf_cluster": jnp.where(solved, jnp.sum(in_cluster), 0).astype(jnp.int8),
            "mlrf_mac": sel.mac,
            "mlrf_mac_margin": sel.margin,
            "mlrf_dominance": jnp.where(good, sel.dominance, jnp.nan),
            "mlrf_runner_up_hz": jnp.where(
                good & (sel.runner_up >= 0), f[jnp.maximum(sel.runner_up, 0)], jnp.nan
            ),
            "mlrf_runner_up_share": jnp.where(good, sel.runner_share, jnp.nan),
            "mlrf_participation": jnp.where(good, sel.participation, jnp.nan),
            "status": status,
        }
        if tracked:
            out["track_scores"] = sel.scores
            out["track_injective"] = sel.injective
        if gradients:
            out["grad"] = {n: jnp.where(good, g, jnp.nan) for n, g in grad.items()}
        if details:
            out["modes"] = modes
            out["mass"] = m
        return out

    return evaluate_one
