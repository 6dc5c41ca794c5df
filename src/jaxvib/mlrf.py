"""Which mode is the MLRF: named, stated selection rules.

The paper never defines its "minimum longitudinal resonance frequency" by a formula, so jaxvib
makes the choice explicit. A rule is written as text (CLI ``--rule``, study files):

``lowest``
    the lowest mode overall.
``mode:N``
    the N-th lowest mode (1-based, as the mode tables print it).
``share:TARGETS>=X``
    the lowest mode whose kinetic-energy share in TARGETS is at least X (0 < X <= 1). TARGETS
    is a comma list of bodies (``Tg``, ``dv``, ``tBR``...), DOF names (``ph_Tg``) or groups
    (``tyres``, ``front_tyres``, ``rear_tyres``, ``blocks``, ``feet``, ``tanks``).
``mac:RULE``
    at the nominal design pick a mode by RULE; in every other design the mode with the largest
    mass-weighted modal assurance criterion against it, MAC_j = (phi_ref^T M x_j)^2 /
    (phi_ref^T M phi_ref) for M-normalised x_j, so a design's MLRF is the same physical mode
    even when modes swap order.

The default, ``share:rear_tyres>=0.5``, is argued in the README ("Which mode is the MLRF").
Selection is discrete and carries no derivative; the MLRF's derivative is that of the selected
eigenvalue (see :mod:`jaxvib.modal`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxvib.assemble import mass_stiffness
from jaxvib.modal import Modes, modes_from_matrices
from jaxvib.models import Model

DEFAULT_RULE = "share:rear_tyres>=0.5"
# A tracked mode is AMBIGUOUS when its (summed) MAC is below TRACK_MAC_MIN or beats the
# runner-up by less than TRACK_MARGIN_MIN.
TRACK_MAC_MIN = 0.5
TRACK_MARGIN_MIN = 0.1


class RuleError(ValueError):
    """An MLRF rule string that cannot be read; the message says what was expected."""


@dataclass(frozen=True)
class MlrfRule:
    """A parsed MLRF rule bound to a model (and, for ``mac``, to a reference shape)."""

    text: str
    kind: str  # "lowest" | "mode" | "share" | "mac"
    mode: int = 0  # 0-based index for "mode"
    body_mask: tuple[float, ...] = ()  # per body, 1.0 if targeted ("share")
    dof_mask: tuple[float, ...] = ()  # per DOF, 1.0 if targeted ("share")
    threshold: float = 0.5
    base: MlrfRule | None = None  # "mac": the rule that picks the reference mode
    reference: tuple[float, ...] | None = None  # "mac": reference shape, set by ``bind``

    def __str__(self) -> str:
        return self.text


def parse_rule(text: str, model: Model) -> MlrfRule:
    """Read a rule string (see module doc) for ``model``; raise :class:`RuleError` if bad."""
    text = text.strip()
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
            raise RuleError(f"rule {text!r}: expected share:TARGETS>=X, e.g. share:Tg>=0.5")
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
    if head == "mac":
        base = parse_rule(rest, model)
        if base.kind == "mac":
            raise RuleError(f"rule {text!r}: mac:RULE takes a non-mac RULE")
        return MlrfRule(text, "mac", base=base)
    raise RuleError(
        f"unknown MLRF rule {text!r}; expected lowest, mode:N, share:TARGETS>=X or mac:RULE"
    )


class Selection(NamedTuple):
    """The rule's choice in one solved design (all JAX scalars/arrays, jittable).

    ``index`` int32 0-based; ``found`` bool; ``mac``/``margin`` the tracking confidence (NaN
    for rules that do not track); ``scores`` the (reference clusters, modes) summed-MAC matrix
    of a ``mac`` rule ((1, 1) zeros otherwise); ``injective`` whether the per-mode best
    clusters form a feasible assignment (then it is the optimal one); ``ambiguous`` whether the
    match is below the thresholds (the evaluator gives such samples status AMBIGUOUS).
    """

    index: jnp.ndarray
    found: jnp.ndarray
    mac: jnp.ndarray
    margin: jnp.ndarray
    scores: jnp.ndarray
    injective: jnp.ndarray
    ambiguous: jnp.ndarray


def _plain(index, found) -> Selection:
    nan = jnp.float64(jnp.nan)
    return Selection(
        jnp.asarray(index, jnp.int32), found, nan, nan, jnp.zeros((1, 1)), jnp.bool_(True),
        jnp.bool_(False),
    )  # fmt: skip


def select_mode(rule: MlrfRule, modes: Modes, m: jnp.ndarray) -> Selection:
    """The rule's mode in one solved design; ``m`` is its mass matrix. Pure and jittable.

    ``found`` is False when no mode passes a ``share`` threshold (index is then 0) or the
    solve failed.
    """
    if rule.kind == "lowest":
        return _plain(0, modes.ok)
    if rule.kind == "mode":
        return _plain(rule.mode, modes.ok)
    if rule.kind == "share":
        if rule.body_mask:
            share = jnp.asarray(rule.body_mask) @ modes.body_shares
        else:
            share = jnp.asarray(rule.dof_mask) @ modes.dof_shares
        passing = share >= rule.threshold
        return _plain(jnp.argmax(passing), jnp.any(passing) & modes.ok)
    if rule.kind == "mac":
        if rule.reference is None:
            raise RuleError(f"rule {rule.text!r} is not bound to a nominal design; use bind()")
        ref = jnp.asarray(rule.reference)
        m = jax.lax.stop_gradient(m)
        mref = m @ ref
        mac = (mref @ modes.shapes) ** 2 / (ref @ mref)
        index = jnp.argmax(mac).astype(jnp.int32)
        best = mac[index]
        margin = best - jnp.max(jnp.where(jnp.arange(mac.shape[0]) == index, -jnp.inf, mac))
        ambiguous = (best < TRACK_MAC_MIN) | (margin < TRACK_MARGIN_MIN)
        return Selection(index, modes.ok, best, margin, mac[None, :], jnp.bool_(True), ambiguous)
    raise RuleError(f"unknown rule kind {rule.kind!r}")


def bind(rule: MlrfRule, model: Model, nominal: Mapping, *, formulation: str) -> MlrfRule:
    """Fix a ``mac`` rule's reference shape at the ``nominal`` design; other rules pass."""
    if rule.kind != "mac":
        return rule
    p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in nominal.items()}
    m, k = mass_stiffness(model, p, formulation=formulation)
    modes = modes_from_matrices(model, p, m, k, formulation=formulation)
    sel = select_mode(rule.base, modes, m)
    index, found = sel.index, sel.found
    if not bool(found):
        raise RuleError(f"rule {rule.text!r}: no mode of the nominal design passes {rule.base}")
    shape = np.asarray(modes.shapes)[:, int(index)]
    return MlrfRule(rule.text, "mac", base=rule.base, reference=tuple(float(v) for v in shape))
