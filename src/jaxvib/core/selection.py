"""A rule of :mod:`jaxvib.core.mlrf` applied to one solved design, inside compiled code.

:func:`select_mode` is the selection (pure, jittable); :func:`solve_and_select` chains the
assembly, the solve and the selection; :func:`bind` fixes a ``mac`` rule's reference at its
nominal design.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxvib.core.mlrf import (
    TRACK_MAC_MIN,
    TRACK_MARGIN_MIN,
    MlrfRule,
    RuleError,
    nominal_clusters,
)
from jaxvib.core.modal import CLUSTER_RTOL, Modes, assemble_and_solve
from jaxvib.models import Model


class Selection(NamedTuple):
    """The rule's choice in one solved design (all JAX scalars/arrays, jittable).

    ``index`` int32 0-based; ``found`` bool; ``mac``/``margin`` the tracking confidence (NaN
    for rules that do not track); ``scores`` the (reference clusters, modes) summed-MAC matrix
    of a ``mac`` rule ((1, 1) zeros otherwise); ``injective`` whether the per-mode best
    clusters form a feasible assignment (then it is the optimal one); ``ambiguous`` whether the
    match is below the thresholds (the evaluator gives such samples status AMBIGUOUS).
    ``dominance`` the chosen mode's fraction of a ``compliance`` rule's measure, ``runner_up``
    the largest other contributor (int32, -1 for other rules) and ``runner_share`` its
    fraction (NaN for other rules); ``participation`` the chosen mode's kinetic-energy share in
    the rule's DOF (NaN for other rules); ``mixed`` whether the choice's lead over the runner-up
    is at or below the rule's threshold or its participation below the rule's minimum (the
    evaluator gives such samples status MIXED).
    """

    index: jnp.ndarray
    found: jnp.ndarray
    mac: jnp.ndarray
    margin: jnp.ndarray
    scores: jnp.ndarray
    injective: jnp.ndarray
    ambiguous: jnp.ndarray
    dominance: jnp.ndarray
    runner_up: jnp.ndarray
    runner_share: jnp.ndarray
    participation: jnp.ndarray
    mixed: jnp.ndarray


def _selection(index, found, **fields) -> Selection:
    nan = jnp.float64(jnp.nan)
    base = {
        "mac": nan, "margin": nan, "scores": jnp.zeros((1, 1)), "injective": jnp.bool_(True),
        "ambiguous": jnp.bool_(False), "dominance": nan, "runner_up": jnp.int32(-1),
        "runner_share": nan, "participation": nan, "mixed": jnp.bool_(False),
    }  # fmt: skip
    base.update(fields)
    return Selection(jnp.asarray(index, jnp.int32), found, **base)


def compliance_fractions(eigenvalues, shapes_row, frequencies):
    """Each mode's fraction of the static compliance of one DOF, repeated eigenvalues summed.

    ``shapes_row`` (n,) holds the DOF's entry of every M-normalised mode. Contributions
    x_j[d]^2 / lambda_j of modes closer than ``CLUSTER_RTOL`` in frequency are added, and
    every member of such a cluster carries the cluster's sum, so the fraction does not depend
    on the basis the eigensolver picked inside a repeated eigenvalue. Pure, jittable.
    """
    contribution = shapes_row**2 / jnp.abs(eigenvalues)
    f = jnp.abs(frequencies)
    same = jnp.abs(f[:, None] - f[None, :]) <= CLUSTER_RTOL * f[None, :]
    summed = jnp.sum(jnp.where(same, contribution[:, None], 0.0), axis=0)
    return summed / jnp.sum(contribution), same


def _select_compliance(rule: MlrfRule, modes: Modes, m: jnp.ndarray) -> Selection:
    fraction, same = compliance_fractions(
        modes.eigenvalues, modes.shapes[rule.mode], modes.frequencies_hz
    )
    index = jnp.argmax(fraction)  # the lowest member of the dominant cluster
    others = jnp.where(same[:, index], -jnp.inf, fraction)
    runner = jnp.argmax(others)
    dominance = fraction[index]
    runner_share = jnp.where(jnp.isfinite(others[runner]), others[runner], 0.0)
    # the pick's lead: its part over the runner-up's (the parts share one total); a lone
    # contributor leads by any factor
    leads = dominance > rule.threshold * runner_share
    # the DOF's kinetic-energy share x_d (M x)_d, averaged over a repeated eigenvalue's members
    # (their sum is that of the M-orthogonal projector on its space: basis-free)
    d = rule.mode
    energy = modes.shapes[d] * (jax.lax.stop_gradient(m)[d] @ modes.shapes)
    members = same[:, index]
    participation = jnp.sum(jnp.where(members, energy, 0.0)) / jnp.sum(members)
    return _selection(
        index, modes.ok, dominance=dominance, runner_up=runner.astype(jnp.int32),
        runner_share=runner_share, participation=participation,
        mixed=~leads | ~(participation >= rule.participation),
    )  # fmt: skip


def select_mode(rule: MlrfRule, modes: Modes, m: jnp.ndarray) -> Selection:
    """The rule's mode in one solved design; ``m`` is its mass matrix. Pure and jittable.

    ``found`` is False when no mode passes a ``share`` threshold (index is then 0) or the
    solve failed.
    """
    if rule.kind == "lowest":
        return _selection(0, modes.ok)
    if rule.kind == "mode":
        return _selection(rule.mode, modes.ok)
    if rule.kind == "compliance":
        return _select_compliance(rule, modes, m)
    if rule.kind == "share":
        if rule.body_mask:
            share = jnp.asarray(rule.body_mask) @ modes.body_shares
        else:
            share = jnp.asarray(rule.dof_mask) @ modes.dof_shares
        passing = share >= rule.threshold
        return _selection(jnp.argmax(passing), jnp.any(passing) & modes.ok)
    if rule.kind == "mac":
        if rule.reference is None:
            raise RuleError(f"rule {rule.text!r} is not bound to a nominal design; use bind()")
        scores = cluster_scores(rule, modes.shapes, jax.lax.stop_gradient(m))
        best = jnp.argmax(scores, axis=0)  # each sample mode's best reference cluster
        sizes = jnp.asarray(rule.cluster_sizes)
        counts = jnp.sum(best[None, :] == jnp.arange(sizes.shape[0])[:, None], axis=1)
        injective = jnp.all(counts == sizes)
        members = best == rule.clusters[rule.target]
        index, mac, margin = pick_in_cluster(rule, scores, members)
        ambiguous = ~injective | (mac < TRACK_MAC_MIN) | (margin < TRACK_MARGIN_MIN)
        return _selection(
            index, modes.ok, mac=mac, margin=margin, scores=scores, injective=injective,
            ambiguous=ambiguous,
        )  # fmt: skip
    raise RuleError(f"unknown rule kind {rule.kind!r}")


def solve_and_select(
    model: Model, p: Mapping, rule: MlrfRule, *, formulation: str, shares: bool = True
):
    """(M, K, Modes, Selection) of one design: assemble (eq. 6), solve (eq. 7) and apply the
    rule; the one place the three steps are chained. ``shares=False``: the modes' shares are
    not computed (None), for a rule that does not read them (not ``share``) and a caller that
    needs only the selected mode's. Pure: jits, vmaps, differentiates."""
    if not shares and rule.kind == "share":
        raise ValueError(f"rule {rule.text!r} reads the modes' shares")
    m, k, modes = assemble_and_solve(model, p, formulation=formulation, shares=shares)
    return m, k, modes, select_mode(rule, modes, m)


def fixed_order_matmul(a, b, xp=jnp):
    """``a @ b`` summed over the inner index in a fixed order (0, 1, ..., k-1): its rounding
    does not depend on how many threads the matrix-product kernel uses (in-process, pool and
    Dask workers differ there), so rows stay bit-identical whatever executor computed them.

    In JAX the sum is a ``fori_loop`` of rank-one updates: a loop's operands are materialised
    once, where XLA fuses the assembly of ``a`` (the mass matrix) into a broadcast product's
    reduction and recomputes it for each of the n^3 products. Same order, same bits.
    """
    if xp is not jnp:
        return xp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)

    def update(j, acc):
        column = jax.lax.dynamic_index_in_dim(a, j, -1, keepdims=True)
        row = jax.lax.dynamic_index_in_dim(b, j, -2, keepdims=True)
        return acc + column * row

    return jax.lax.fori_loop(1, a.shape[-1], update, a[..., :, :1] * b[..., :1, :])


def cluster_scores(rule: MlrfRule, shapes, m, xp=jnp):
    """(r, n) summed MAC of each sample mode (columns of M-normalised ``shapes``) against each
    nominal reference cluster; ``m`` is the sample's mass matrix. Works with jnp and numpy."""
    ref = xp.asarray(rule.reference)
    mref = fixed_order_matmul(m, ref, xp)
    mac = fixed_order_matmul(mref.T, shapes, xp) ** 2 / xp.sum(ref * mref, axis=0)[:, None]
    clusters = np.asarray(rule.clusters)
    onehot = clusters[None, :] == np.arange(clusters.max() + 1)[:, None]
    return xp.sum(xp.where(xp.asarray(onehot)[:, :, None], mac[None, :, :], 0.0), axis=1)


def pick_in_cluster(rule: MlrfRule, scores, members, xp=jnp):
    """(index, mac, margin) given which sample modes (bool (n,)) hold the target's cluster."""
    row = scores[rule.clusters[rule.target]]
    size = rule.cluster_sizes[rule.clusters[rule.target]]
    order = xp.cumsum(members) - 1
    index = xp.argmax(members & (order == rule.rank)).astype(xp.int32)
    mac = xp.sum(xp.where(members, row, 0.0)) / size
    margin = xp.min(xp.where(members, row, xp.inf)) - xp.max(xp.where(members, -xp.inf, row))
    return index, mac, margin


_SOLVERS: dict = {}


def _nominal_solver(model: Model, formulation: str):
    key = (model.name, id(model), formulation)
    if key not in _SOLVERS:
        _SOLVERS[key] = jax.jit(
            lambda p, base: solve_and_select(model, p, base, formulation=formulation),
            static_argnums=1,
        )
    return _SOLVERS[key]


def bind(rule: MlrfRule, model: Model, nominal: Mapping, *, formulation: str) -> MlrfRule:
    """Fix a ``mac`` rule's reference at the ``nominal`` design; other rules pass unchanged."""
    if rule.kind != "mac":
        return rule

    p = {k: jnp.asarray(float(v), dtype=jnp.float64) for k, v in nominal.items()}
    _, _, modes, sel = _nominal_solver(model, formulation)(p, rule.base)
    if not bool(sel.found):
        raise RuleError(f"rule {rule.text!r}: no mode of the nominal design passes {rule.base}")
    shapes = np.asarray(modes.shapes)
    return replace(
        rule,
        reference=tuple(tuple(float(v) for v in row) for row in shapes),
        clusters=nominal_clusters(np.asarray(modes.frequencies_hz)),
        target=int(sel.index),
    )
