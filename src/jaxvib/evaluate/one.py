"""The pure evaluator of ONE design: inputs -> (M, K) -> modes -> the MLRF rule's mode.

Its stages, each a function of this module: :func:`assemble` (M, K), :func:`solve` (the
modes), :func:`select` (the rule's mode and its cluster), :func:`status_of`, :func:`outputs`
(the row) and :func:`gradient`; the host stage (labels, a ``mac`` rule's tracking, the
gradient of a cluster wider than :data:`GRADIENT_COLUMNS`) is
:meth:`jaxvib.evaluate.compiled.CompiledBatch.finish`. ``benchmarks/throughput.py`` times
these same stages.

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
one-design report gives); ``SOLVE_FAILED`` for another non-finite solve (the batch redoes
a spectral one by the full solve: :func:`solve_spectral`); ``UNSTABLE`` when some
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
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxvib.core import spectral as spectrum  # not `spectral`: make_plan's flag
from jaxvib.core.assemble import mass_stiffness
from jaxvib.core.mlrf import MlrfRule
from jaxvib.core.modal import (
    CLUSTER_RTOL,
    Modes,
    diagonal_reduction,
    frequencies_hz,
    mass_resolved,
    modes_from_matrices,
    roundoff_tolerance,
)
from jaxvib.core.selection import Selection, compliance_fractions, select_mode
from jaxvib.jaxsetup import configure
from jaxvib.models import Model, apply_inputs
from jaxvib.status import Status

# Statuses whose row carries the selected mode's numbers (frequency, gradient, confidence).
_NUMBERED = (Status.OK, Status.MIXED, Status.AMBIGUOUS)

# Consecutive modes the gradient stage reads, from the first member of the selected mode's
# cluster: a simple mode or a mirror-image pair (every row of the howitzer's default study
# is simple). A row whose cluster is larger is flagged by ``mlrf_cluster`` and its gradient
# recomputed from every mode by the host stage (:meth:`jaxvib.evaluate.compiled.
# CompiledBatch.finish`): the window costs 2 modes' energies instead of n_dof.
GRADIENT_COLUMNS = 2


@dataclass(frozen=True)
class Plan:
    """What every stage of one evaluator reads: fixed when the evaluator is made."""

    model: Model
    formulation: str
    rule: MlrfRule
    targets: Mapping[str, Mapping[str, float]]
    n_freq: int
    columns: int  # modes the gradient stage reads (``model.n_dof``: all of them)
    lean: bool  # only the selected mode's shares are formed
    details: bool
    # the solve forms the rule DOF's row of the modes and one shape (:func:`solve_spectral`)
    spectral: bool = False

    @property
    def diagonal(self) -> bool:
        return self.formulation in self.model.diagonal_mass


class Pick(NamedTuple):
    """The select stage's result: the mode ``index`` (the rule's, or the forced one), whether
    it was ``found``, the rule's :class:`Selection`, each mode's relative distance ``rel`` in
    frequency, its ``in_cluster`` mask and the gradient's ``weights`` (the cluster mean's)."""

    index: jnp.ndarray
    found: jnp.ndarray
    sel: Selection
    rel: jnp.ndarray
    in_cluster: jnp.ndarray
    weights: jnp.ndarray


def assemble(plan: Plan, x: Mapping, p: Mapping):
    """(every parameter, M, K) of one design (eq. 6)."""
    full = apply_inputs(plan.targets, x, p)
    m, k = mass_stiffness(plan.model, full, formulation=plan.formulation)
    return full, m, k


def solve(plan: Plan, full: Mapping, m, k, force=-1) -> Modes:
    """The modes of (K, M) (eq. 7); every mode's shares only where the rule or a
    one-design report reads them (:func:`solve_spectral` where ``plan.spectral``)."""
    if plan.spectral:
        return solve_spectral(plan, m, k, force)
    return modes_from_matrices(
        plan.model, full, m, k, formulation=plan.formulation, shares=not plan.lean
    )


def solve_spectral(plan: Plan, m, k, force) -> Modes:
    """:class:`Modes` holding what a compliance rule and the row read, for a diagonal M:
    every eigenvalue, the rule DOF's row of the shapes (``spectral.dof_spectrum``) and the shape
    of the rule's mode (or ``force``'s); the rest of ``shapes`` is 0 and unread (the select
    stage reads the row, the outputs and the ``plan.columns`` = 1 gradient the column, and
    the host stage redoes a clustered row's gradient from every mode). ``ok`` is also False
    where the row's squares miss 1 by more than ``spectral.SPECTRAL_EXCESS`` n eps (the DOF
    barely couples to some mode): the host stage redoes such a SOLVE_FAILED row in full."""
    d = plan.rule.mode
    scale, a = diagonal_reduction(m, k)
    spec = spectrum.dof_spectrum(a, d)
    lam = spec.eigenvalues
    f = frequencies_hz(lam)
    row = scale[d] * jnp.sqrt(spec.row_squared)
    fraction, _ = compliance_fractions(lam, row, f)
    index = jnp.where(force >= 0, force, jnp.argmax(fraction))
    column = scale * spectrum.dof_spectrum_vector(spec, index)
    # the row last, so the select stage reads these bits and picks this index (``shape_formed``
    # checks); at the pick, with the column's sign (same square) as the gradient reads it
    row = row.at[index].set(jnp.copysign(row[index], column[d]))
    shapes = jnp.zeros_like(a).at[:, index].set(column).at[d].set(row)
    limit = spectrum.SPECTRAL_EXCESS * a.shape[0] * jnp.finfo(a.dtype).eps
    resolved = jnp.abs(spec.excess) <= limit
    return Modes(lam, f, shapes, None, None, jnp.all(jnp.isfinite(lam)) & resolved)


def shape_formed(plan: Plan, modes: Modes, index):
    """Whether the solve formed mode ``index``'s shape (:func:`solve_spectral` forms its own
    pick's only): a row that picked another is SOLVE_FAILED, redone in full, not zeros."""
    if not plan.spectral:
        return jnp.bool_(True)
    off_row = jnp.arange(plan.model.n_dof) != plan.rule.mode
    return jnp.any(off_row & (modes.shapes[:, index] != 0))


def select(plan: Plan, modes: Modes, m, force) -> Pick:
    """The rule's mode (or ``force`` >= 0), its cluster and the gradient's weights."""
    sel = select_mode(plan.rule, modes, m)
    forced = force >= 0
    index = jnp.where(forced, force, sel.index).astype(jnp.int32)
    found = jnp.where(forced, modes.ok, sel.found)
    f = jax.lax.stop_gradient(modes.frequencies_hz)
    rel = jnp.abs(f - f[index]) / jnp.abs(f[index])
    in_cluster = rel <= CLUSTER_RTOL
    # the gradient target: the selected frequency, or the cluster mean where repeated
    weights = in_cluster / jnp.sum(in_cluster)
    return Pick(index, found, sel, rel, in_cluster, weights)


def gradient(plan: Plan, x: Mapping, p: Mapping, modes: Modes, pick: Pick) -> dict:
    """d (weights @ f) / d x from the energies at the fixed M-normalised modes.

    d lambda_i = x_i^T (dK - lambda_i dM) x_i (the rule of ``modal.generalized_eigh``). The
    energies are quadratic forms (eq. 1, 2: no linear or constant terms), so x^T K x = 2 V(x)
    and x^T M x = 2 T(x) exactly, and the gradient is that of sum_i c_i (2 V(x_i; theta) -
    2 lambda_i T(x_i; theta)) with c_i = weights_i d f_i / d lambda_i = weights_i / (4 pi
    sqrt(lambda_i)): one reverse pass through the energies at the modes, not through the
    Hessian assembly and the solve. Only the cluster's weights are nonzero, so only
    ``plan.columns`` consecutive modes from its first member are read. Over a cluster the
    sum of x_i^T dK x_i is the trace of dK on its eigenspace, the same in any basis of it;
    the lambda_i and c_i of its members differ by at most the cluster's width (relative
    2 CLUSTER_RTOL in frequency), and so may the gradient between two bases (tests/
    test_cluster compares it with the basis-free form at the cluster's mean eigenvalue).
    """
    lam = jax.lax.stop_gradient(modes.eigenvalues)
    shapes = jax.lax.stop_gradient(modes.shapes)
    c = pick.weights / (4.0 * jnp.pi * jnp.sqrt(jnp.abs(lam)))
    n, g = lam.shape[0], plan.columns
    if g < n:  # the window [start, start + g) holding the cluster (its members are adjacent)
        start = jnp.minimum(jnp.argmax(pick.in_cluster), n - g)
        lam, c = (jax.lax.dynamic_slice_in_dim(v, start, g) for v in (lam, c))
        shapes = jax.lax.dynamic_slice_in_dim(shapes, start, g, axis=1)
    model, form = plan.model, plan.formulation

    def weighted(xx):
        full = apply_inputs(plan.targets, xx, p)
        kq = jax.vmap(lambda q: 2.0 * model.potential(q, full), in_axes=1)(shapes)
        mq = jax.vmap(lambda q: 2.0 * jnp.sum(model.kinetic_terms(q, full, form)), in_axes=1)(
            shapes
        )
        return jnp.sum(c * (kq - lam * mq))

    return jax.grad(weighted)(x)


def status_of(plan: Plan, modes: Modes, mass_ok, pick: Pick, force):
    """The row's :class:`Status` (int8): the first true condition of the module doc's ladder."""
    lam = modes.eigenvalues
    tol = roundoff_tolerance(plan.model.n_dof)
    resolved = jnp.all(lam > tol * jnp.max(jnp.abs(lam)))
    ladder = (
        (~mass_ok, Status.MASS_NOT_PD),
        (~modes.ok | ~shape_formed(plan, modes, pick.index), Status.SOLVE_FAILED),
        (~resolved, Status.UNSTABLE),
        (~pick.found, Status.NO_MODE),
        (pick.sel.ambiguous & (force < 0), Status.AMBIGUOUS),
        (pick.sel.mixed, Status.MIXED),
    )
    status = jnp.int8(int(Status.OK))
    for condition, code in reversed(ladder):  # the first true condition wins
        status = jnp.where(condition, jnp.int8(int(code)), status)
    return status


def selected_shares(plan: Plan, full: Mapping, modes: Modes, m, index):
    """The selected mode's (DOF shares, body shares): from its own column where the solve
    formed no shares (nothing else reads the others)."""
    if not plan.lean:
        return modes.dof_shares[:, index], modes.body_shares[:, index]
    col = modes.shapes[:, index]
    energy = plan.model.kinetic_terms(col, full, plan.formulation)
    return col * (m @ col), energy / jnp.sum(energy)


def outputs(plan: Plan, full: Mapping, modes: Modes, m, mass_ok, pick: Pick, status) -> dict:
    """The row: frequencies, the selected mode's number, name and diagnostics, its status."""
    model, index, sel = plan.model, pick.index, pick.sel
    # MIXED rows keep their numbers (statistics use them by default); an AMBIGUOUS row keeps
    # the compiled match's, for the host's tracking (evaluate.cache) to confirm or replace
    good = numbered(status)
    dof_column, body_column = selected_shares(plan, full, modes, m, index)
    top_shares, top_dofs = jax.lax.top_k(dof_column, 2)
    lam, f = modes.eigenvalues, modes.frequencies_hz
    gap = jnp.min(jnp.where(jnp.arange(lam.shape[0]) == index, jnp.inf, pick.rel))
    frame = jnp.asarray([float(b in model.frame_bodies) for b in model.bodies])
    solved = modes.ok & mass_ok
    out = {
        "frequencies_hz": jnp.where(solved, f[: plan.n_freq], jnp.nan),
        "mlrf_hz": jnp.where(good, f[index], jnp.nan),
        "mlrf_mode": index,
        "mlrf_top_dofs": top_dofs.astype(jnp.int32),
        "mlrf_top_shares": top_shares,
        "mlrf_frame_share": jnp.where(solved, frame @ body_column, jnp.nan),
        "mlrf_gap": jnp.where(solved, gap, jnp.nan),
        "mlrf_cluster": jnp.where(solved, jnp.sum(pick.in_cluster), 0).astype(jnp.int8),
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
    if plan.rule.kind == "mac":
        out["track_scores"] = sel.scores
        out["track_injective"] = sel.injective
    if plan.details:
        out["modes"] = modes
        out["mass"] = m
    return out


def numbered(status):
    """Whether a row carries the selected mode's numbers (ok, mixed or ambiguous)."""
    return jnp.isin(status, jnp.asarray([int(s) for s in _NUMBERED], dtype=jnp.int8))


def make_plan(
    model: Model,
    *,
    formulation: str,
    rule: MlrfRule,
    n_frequencies: int = 6,
    inputs: Mapping[str, Mapping[str, float]] | None = None,
    details: bool = False,
    gradient_columns: int | None = GRADIENT_COLUMNS,
    spectral: bool = False,
) -> Plan:
    """The :class:`Plan` of :func:`make_evaluator`'s arguments, checked. ``spectral``: by
    :func:`solve_spectral` where it serves, for a caller that redoes its SOLVE_FAILED rows and
    clustered rows' gradients (:class:`jaxvib.evaluate.compiled.CompiledBatch`)."""
    configure()
    model.check_formulation(formulation)
    if rule.kind == "mac" and rule.reference is None:
        raise ValueError(f"rule {rule.text!r} must be bound to a nominal design first (bind)")
    columns = model.n_dof if gradient_columns is None else min(int(gradient_columns), model.n_dof)
    # share rules read every mode's shares to choose, one-design reports output them all
    lean = rule.kind != "share" and not details
    # compliance, diagonal mass, no details, a gradient window, the kernel reachable; else full
    spectral = bool(
        spectral and lean and rule.kind == "compliance" and columns < model.n_dof
        and formulation in model.diagonal_mass
        and spectrum.spectral_supported(jax.default_backend())
    )  # fmt: skip
    return Plan(
        model=model,
        formulation=formulation,
        rule=rule,
        targets={name: dict(t) for name, t in (inputs or {}).items()},
        n_freq=int(n_frequencies),
        columns=1 if spectral else columns,
        lean=lean,
        details=details,
        spectral=spectral,
    )


def evaluate_stages(plan: Plan, x: Mapping, p: Mapping, force, gradients: bool) -> dict:
    """The stages in order, one design: assemble, solve, select, status, outputs, gradient."""
    full, m, k = assemble(plan, x, p)
    modes = solve(plan, full, m, k, force)
    pick = select(plan, modes, m, force)
    mass_ok = mass_resolved(m, plan.diagonal)
    status = status_of(plan, modes, mass_ok, pick, force)
    out = outputs(plan, full, modes, m, mass_ok, pick, status)
    if gradients:
        grad = gradient(plan, x, p, modes, pick)
        out["grad"] = {n: jnp.where(numbered(status), g, jnp.nan) for n, g in grad.items()}
    return out


def make_evaluator(
    model: Model,
    *,
    formulation: str,
    rule: MlrfRule,
    n_frequencies: int = 6,
    inputs: Mapping[str, Mapping[str, float]] | None = None,
    gradients: bool = False,
    details: bool = False,
    gradient_columns: int | None = GRADIENT_COLUMNS,
    spectral: bool = False,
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
    failed design's numbers are NaN. ``gradient_columns``: how many consecutive modes around
    the selected one the gradient reads (None: all); a row whose ``mlrf_cluster`` exceeds it
    has a wrong gradient here, and the batch's host stage recomputes it with None.
    ``spectral``: see :func:`make_plan` (the batch's host stage completes such rows)."""
    plan = make_plan(
        model, formulation=formulation, rule=rule, n_frequencies=n_frequencies,
        inputs=inputs, details=details, gradient_columns=gradient_columns, spectral=spectral,
    )  # fmt: skip
    return evaluator_of(plan, gradients)


def evaluator_of(plan: Plan, gradients: bool) -> Callable[..., dict]:
    """:func:`make_evaluator`'s ``evaluate_one(x, p, force=-1)`` of a :class:`Plan` made."""

    def evaluate_one(x: Mapping, p: Mapping, force=-1) -> dict:
        return evaluate_stages(plan, x, p, jnp.asarray(force, dtype=jnp.int32), gradients)

    return evaluate_one
