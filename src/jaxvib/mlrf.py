"""Which mode is the MLRF: named, stated selection rules.

The paper never defines its "minimum longitudinal resonance frequency" by a formula, so jaxvib
makes the choice explicit. A rule is written as text (CLI ``--rule``, study files), or as the
name of one of the model's presets (``model.presets``; :attr:`MlrfRule.name` keeps the name,
:attr:`MlrfRule.text` the resolved rule):

``lowest``
    the lowest mode overall.
``mode:N``
    the N-th lowest mode (1-based, as the mode tables print it).
``share:TARGETS>=X``
    the lowest mode whose kinetic-energy share in TARGETS is at least X (0 < X <= 1). TARGETS
    is a comma list of the model's bodies, DOF names or body groups (``model.groups``).
``compliance:DOF`` (or ``compliance:DOF>X``)
    the mode that carries the largest part of the static compliance of DOF: for M-normalised
    modes x_j, (K^-1)_dd = sum_j x_j[d]^2 / lambda_j, and mode j's fraction is
    x_j[d]^2 / lambda_j / (K^-1)_dd (modes within ``modal.CLUSTER_RTOL`` of each other are one
    eigenvalue: their contributions are summed, because inside a repeated eigenvalue single
    eigenvectors are arbitrary). A static generalised force on DOF d stores the strain energy
    F^2 (K^-1)_dd / 2, and this is the mode that stores most of it: the resonance a load on d
    excites most. The row is MIXED unless the chosen fraction exceeds X (default
    ``DOMINANCE_MIN`` = 1/2): above one half the largest contributor is unique and stays the
    largest along any path on which it stays above one half, so the MLRF is continuous there.
    Confidence: ``mlrf_dominance`` (the fraction) and the runner-up's frequency and fraction.
``mac:RULE``
    at the nominal design pick a mode by RULE, then follow it into every other design by the
    mass-weighted modal assurance criterion (MAC). The nominal modes are grouped into clusters
    (neighbours closer than ``TRACK_CLUSTER_RTOL`` in frequency, chained): inside a
    near-degenerate cluster single eigenvectors rotate freely, so a cluster is tracked as a
    subspace by its summed MAC S_kj = sum_{i in cluster k} (phi_i^T M x_j)^2 / (phi_i^T M
    phi_i) (the squared cosine between x_j and the cluster's span). Every sample mode is then
    assigned to a reference cluster one-to-one (cluster k takes as many modes as it has): when
    each sample mode's best cluster already fills every cluster exactly, that assignment is the
    optimal one (it attains the column-wise maxima); otherwise the host solves the linear
    assignment (``scipy.optimize.linear_sum_assignment``) for that sample. The MLRF is the
    mode of the target's cluster at the target's rank inside it. Confidence: ``mlrf_mac`` (the
    cluster's mean summed MAC, the plain MAC for a simple mode) and ``mlrf_mac_margin`` (its
    weakest member's S minus the best S among modes outside it); below ``TRACK_MAC_MIN`` or
    ``TRACK_MARGIN_MIN`` the evaluator steps from the nominal design to the sample in
    ``CONTINUATION_STEPS`` increments, re-tracking at each, and marks the sample AMBIGUOUS if
    that does not resolve it.

Selection is discrete and carries no derivative; the MLRF's derivative is that of the selected
eigenvalue (see :mod:`jaxvib.modal`), or of its cluster's mean where it is repeated
(:mod:`jaxvib.evaluate.one`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxvib.modal import CLUSTER_RTOL, Modes, assemble_and_solve
from jaxvib.models import Model

# A compliance rule's choice is MIXED unless it holds more than this fraction: the majority is
# the one level at which the largest contributor is unique and cannot change along a path
# without passing through a mixed design (README, "Which mode is the MLRF").
DOMINANCE_MIN = 0.5
# A tracked mode is AMBIGUOUS when its (summed) MAC is below TRACK_MAC_MIN or beats the
# runner-up by less than TRACK_MARGIN_MIN, after the continuation fallback.
TRACK_MAC_MIN = 0.5
TRACK_MARGIN_MIN = 0.1
# Nominal modes closer than this (relative frequency gap, chained) are tracked as one subspace.
TRACK_CLUSTER_RTOL = 0.01
CONTINUATION_STEPS = 8


class RuleError(ValueError):
    """An MLRF rule string that cannot be read; the message says what was expected."""


@dataclass(frozen=True)
class MlrfRule:
    """A parsed MLRF rule bound to a model (and, for ``mac``, to the nominal modes).

    ``text`` is the resolved rule string, ``name`` the preset name it came from (or the text).
    A bound ``mac`` rule carries ``reference`` (all nominal M-normalised shapes, n_dof x n, as
    nested tuples), ``clusters`` (each nominal mode's cluster id) and ``target`` (the nominal
    mode its base rule picked).
    """

    text: str
    kind: str  # "lowest" | "mode" | "share" | "compliance" | "mac"
    mode: int = 0  # 0-based index for "mode"; the DOF index for "compliance"
    body_mask: tuple[float, ...] = ()  # per body, 1.0 if targeted ("share")
    dof_mask: tuple[float, ...] = ()  # per DOF, 1.0 if targeted ("share")
    threshold: float = 0.5
    base: MlrfRule | None = None  # "mac": the rule that picks the reference mode
    reference: tuple[tuple[float, ...], ...] | None = None  # "mac": nominal shapes (bind)
    clusters: tuple[int, ...] = ()
    target: int = -1
    name: str = field(default="", compare=False)

    def __post_init__(self):
        if not self.name:
            object.__setattr__(self, "name", self.text)

    def __str__(self) -> str:
        return self.text

    @property
    def tracks(self) -> bool:
        return self.kind == "mac"

    @property
    def rank(self) -> int:
        """The target's position inside its nominal cluster (0 = the cluster's lowest)."""
        return sum(1 for c in self.clusters[: self.target] if c == self.clusters[self.target])

    @property
    def cluster_sizes(self) -> tuple[int, ...]:
        return tuple(self.clusters.count(k) for k in range(max(self.clusters) + 1))


def parse_rule(text: str, model: Model) -> MlrfRule:
    """Read a rule string or preset name (see module doc) for ``model``; raise
    :class:`RuleError` if bad."""
    text = text.strip()
    if text in model.presets:
        rule = parse_rule(model.presets[text].rule, model)
        return _renamed(rule, text)
    head, _, rest = text.partition(":")
    if head == "lowest" and not rest:
        return MlrfRule(text, "lowest")
    if head == "mode":
        try:
            number = int(rest)
        except ValueError:
            raise RuleError(f"rule {text!r}: mode:N needs an integer N; got {rest!r}") from None
        if not 1 <= number <= model.n_dof:
            raise RuleError(f"rule {text!r}: N must be in 1..{model.n_dof}; got {number}")
        return MlrfRule(text, "mode", mode=number - 1)
    if head == "share":
        targets, sep, value = rest.partition(">=")
        if not sep:
            raise RuleError(
                f"rule {text!r}: expected share:TARGETS>=X, e.g. share:{model.bodies[0]}>=0.5"
            )
        try:
            threshold = float(value)
        except ValueError:
            raise RuleError(f"rule {text!r}: threshold must be a number; got {value!r}") from None
        if not 0.0 < threshold <= 1.0:
            raise RuleError(f"rule {text!r}: threshold must be in (0, 1]; got {threshold}")
        bodies, dofs = set(), set()
        for name in (t.strip() for t in targets.split(",")):
            if name in model.groups:
                bodies.update(model.groups[name])
            elif name in model.bodies:
                bodies.add(name)
            elif name in model.dof_names:
                dofs.add(name)
            else:
                raise RuleError(
                    f"rule {text!r}: unknown target {name!r}; use a body "
                    f"({', '.join(model.bodies)}), a DOF ({', '.join(model.dof_names)}) "
                    f"or a group ({', '.join(model.groups) or 'none'})"
                )
        if bodies and dofs:
            raise RuleError(f"rule {text!r}: mix either bodies/groups or DOFs, not both")
        return MlrfRule(
            text,
            "share",
            body_mask=tuple(float(b in bodies) for b in model.bodies) if bodies else (),
            dof_mask=tuple(float(d in dofs) for d in model.dof_names) if dofs else (),
            threshold=threshold,
        )
    if head == "compliance":
        return _parse_compliance(text, rest, model)
    if head == "mac":
        base = parse_rule(rest, model)
        if base.kind == "mac":
            raise RuleError(f"rule {text!r}: mac:RULE takes a non-mac RULE")
        return MlrfRule(f"mac:{base.text}", "mac", base=base)
    presets = f" or a preset ({', '.join(model.presets)})" if model.presets else ""
    raise RuleError(
        f"unknown MLRF rule {text!r}; expected lowest, mode:N, share:TARGETS>=X, "
        "compliance:DOF[>X], mac:RULE" + presets
    )


def _parse_compliance(text: str, rest: str, model: Model) -> MlrfRule:
    dof, sep, value = rest.partition(">")
    dof = dof.strip()
    if dof not in model.dof_names:
        raise RuleError(
            f"rule {text!r}: compliance:DOF needs one of the model's DOFs "
            f"({', '.join(model.dof_names)}); got {dof!r}"
        )
    threshold = DOMINANCE_MIN
    if sep:
        try:
            threshold = float(value)
        except ValueError:
            raise RuleError(f"rule {text!r}: threshold must be a number; got {value!r}") from None
        if not 0.0 <= threshold < 1.0:
            raise RuleError(f"rule {text!r}: threshold must be in [0, 1); got {threshold}")
    canonical = f"compliance:{dof}" + (f">{threshold:g}" if threshold != DOMINANCE_MIN else "")
    return MlrfRule(canonical, "compliance", mode=model.dof_names.index(dof), threshold=threshold)


def _renamed(rule: MlrfRule, name: str) -> MlrfRule:
    from dataclasses import replace

    return replace(rule, name=name)


class Selection(NamedTuple):
    """The rule's choice in one solved design (all JAX scalars/arrays, jittable).

    ``index`` int32 0-based; ``found`` bool; ``mac``/``margin`` the tracking confidence (NaN
    for rules that do not track); ``scores`` the (reference clusters, modes) summed-MAC matrix
    of a ``mac`` rule ((1, 1) zeros otherwise); ``injective`` whether the per-mode best
    clusters form a feasible assignment (then it is the optimal one); ``ambiguous`` whether the
    match is below the thresholds (the evaluator gives such samples status AMBIGUOUS).
    ``dominance`` the chosen mode's fraction of a ``compliance`` rule's measure, ``runner_up``
    the largest other contributor (int32, -1 for other rules) and ``runner_share`` its
    fraction (NaN for other rules); ``mixed`` whether the fraction is at or below the rule's
    threshold (the evaluator gives such samples status MIXED).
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
    mixed: jnp.ndarray


def _selection(index, found, **fields) -> Selection:
    nan = jnp.float64(jnp.nan)
    base = {
        "mac": nan, "margin": nan, "scores": jnp.zeros((1, 1)), "injective": jnp.bool_(True),
        "ambiguous": jnp.bool_(False), "dominance": nan, "runner_up": jnp.int32(-1),
        "runner_share": nan, "mixed": jnp.bool_(False),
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


def _select_compliance(rule: MlrfRule, modes: Modes) -> Selection:
    fraction, same = compliance_fractions(
        modes.eigenvalues, modes.shapes[rule.mode], modes.frequencies_hz
    )
    index = jnp.argmax(fraction)  # the lowest member of the dominant cluster
    others = jnp.where(same[:, index], -jnp.inf, fraction)
    runner = jnp.argmax(others)
    dominance = fraction[index]
    return _selection(
        index, modes.ok, dominance=dominance, runner_up=runner.astype(jnp.int32),
        runner_share=jnp.where(jnp.isfinite(others[runner]), others[runner], 0.0),
        mixed=~(dominance > rule.threshold),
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
        return _select_compliance(rule, modes)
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


def solve_and_select(model: Model, p: Mapping, rule: MlrfRule, *, formulation: str):
    """(M, K, Modes, Selection) of one design: assemble (eq. 6), solve (eq. 7) and apply the
    rule; the one place the three steps are chained. Pure: jits, vmaps, differentiates."""
    m, k, modes = assemble_and_solve(model, p, formulation=formulation)
    return m, k, modes, select_mode(rule, modes, m)


def fixed_order_matmul(a, b, xp=jnp):
    """``a @ b`` summed over the inner index in a fixed order (0, 1, ..., k-1): its rounding
    does not depend on how many threads the matrix-product kernel uses (in-process, pool and
    Dask workers differ there), so rows stay bit-identical whatever executor computed them.

    In JAX the sum is a ``fori_loop`` of rank-one updates: written as one broadcast product
    and reduction, XLA fused the assembly of ``a`` (the mass matrix) into the reduction and
    recomputed it for each of the n^3 products; a loop's operands are materialised once (the
    selection stage of ``benchmarks/throughput.py``'s profile fell from 34.9 to 13.8-17.2 us
    per design). Same order, same bits.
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


def nominal_clusters(frequencies_hz) -> tuple[int, ...]:
    """Cluster id of each mode (ascending frequencies): neighbours closer than
    ``TRACK_CLUSTER_RTOL`` (relative) share one, chained."""
    f = np.asarray(frequencies_hz, dtype=float)
    gaps = np.abs(np.diff(f)) / np.maximum(np.abs(f[1:]), np.finfo(float).tiny)
    return tuple(int(c) for c in np.concatenate([[0], np.cumsum(gaps >= TRACK_CLUSTER_RTOL)]))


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
    from dataclasses import replace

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
