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
``compliance:DOF`` (or ``compliance:DOF>R``, ``compliance:DOF>R@P``)
    the mode that carries the largest part of the static compliance of DOF: for M-normalised
    modes x_j, (K^-1)_dd = sum_j x_j[d]^2 / lambda_j, and mode j's part is x_j[d]^2 /
    lambda_j (modes within ``modal.CLUSTER_RTOL`` of each other are one eigenvalue: their
    parts are summed, because inside a repeated eigenvalue single eigenvectors are arbitrary).
    A static generalised force on DOF d stores the strain energy F^2 (K^-1)_dd / 2, and this
    is the mode that stores most of it: the resonance a load on d excites most. Confidence
    compares the pick with its runner-up (docs/mlrf.md): the row is MIXED unless the pick's
    part exceeds R times the runner-up's (default ``LEAD_MIN``; R > 1) and the pick holds at
    least P (default ``PARTICIPATION_MIN``; ``@0`` turns the check off, for a DOF whose
    modes spread their energy over many coordinates) of its kinetic energy in DOF. The choice
    can change only where the two largest parts are equal (lead 1), and the lead is continuous
    in the design between such points, so every change of the pick along a path lies inside a
    band of MIXED designs of positive width. Confidence columns: ``mlrf_dominance`` (the part
    over the total), the runner-up's frequency and part (``mlrf_runner_up_share``) and
    ``mlrf_participation``.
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

This module is the rules' grammar (no JAX: commands that only read or check a rule stay
light); :mod:`jaxvib.core.selection` applies a rule to a solved design. Selection is discrete and
carries no derivative; the MLRF's derivative is that of the selected
eigenvalue (see :mod:`jaxvib.core.modal`), or of its cluster's mean where it is repeated
(:mod:`jaxvib.evaluate.one`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from jaxvib.models import Model

# A compliance rule's choice is MIXED unless its part of the compliance exceeds LEAD_MIN times
# the runner-up's: the pick changes only where the two largest parts tie (lead 1), so a lead
# threshold above 1 puts a band of mixed designs around every change (docs/mlrf.md argues 2).
LEAD_MIN = 2.0
# ... and unless the picked mode holds at least this share of its kinetic energy in the rule's
# DOF: a mode that stores the most pitch compliance while moving mostly in bounce and hop is
# not one an engineer would call a pitch mode (docs/mlrf.md, "A pitch mode").
PARTICIPATION_MIN = 0.2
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
    threshold: float = 0.5  # "share": the minimum share; "compliance": the minimum lead
    participation: float = 0.0  # "compliance": the pick's minimum energy share in the DOF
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
        return _parse_mode(text, rest, model)
    if head == "share":
        return _parse_share(text, rest, model)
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
        "compliance:DOF[>R][@P], mac:RULE" + presets
    )


def _parse_mode(text: str, rest: str, model: Model) -> MlrfRule:
    """``mode:N``: the N-th lowest mode, 1 <= N <= the model's DOFs."""
    try:
        number = int(rest)
    except ValueError:
        raise RuleError(f"rule {text!r}: mode:N needs an integer N; got {rest!r}") from None
    if not 1 <= number <= model.n_dof:
        raise RuleError(f"rule {text!r}: N must be in 1..{model.n_dof}; got {number}")
    return MlrfRule(text, "mode", mode=number - 1)


def _parse_share(text: str, rest: str, model: Model) -> MlrfRule:
    """``share:TARGETS>=X``: the lowest mode with at least X of its energy in the targets
    (bodies and groups, or DOFs)."""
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
    bodies, dofs = _share_targets(text, targets, model)
    return MlrfRule(
        text,
        "share",
        body_mask=tuple(float(b in bodies) for b in model.bodies) if bodies else (),
        dof_mask=tuple(float(d in dofs) for d in model.dof_names) if dofs else (),
        threshold=threshold,
    )


def _share_targets(text: str, targets: str, model: Model) -> tuple[set, set]:
    """The bodies (groups expanded) and the DOFs a share rule names; not both."""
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
    return bodies, dofs


def _parse_compliance(text: str, rest: str, model: Model) -> MlrfRule:
    rest, at, min_part = rest.partition("@")
    dof, sep, value = rest.partition(">")
    dof = dof.strip()
    if dof not in model.dof_names:
        raise RuleError(
            f"rule {text!r}: compliance:DOF needs one of the model's DOFs "
            f"({', '.join(model.dof_names)}); got {dof!r}"
        )
    threshold = LEAD_MIN
    if sep:
        threshold = _rule_number(text, value, "threshold")
        if not 1.0 < threshold < float("inf"):
            raise RuleError(
                f"rule {text!r}: R in compliance:DOF>R is the least ratio of the pick's part of "
                f"the compliance to the runner-up's and must be a finite number above 1; got "
                f"{threshold:g} (up to 0.5.0 it was a share of the total)"
            )
    participation = PARTICIPATION_MIN
    if at:
        participation = _rule_number(text, min_part, "participation")
        if not 0.0 <= participation < 1.0:
            raise RuleError(
                f"rule {text!r}: P in compliance:DOF@P is the least share of the pick's kinetic "
                f"energy in DOF and must be in [0, 1); got {participation:g}"
            )
    canonical = f"compliance:{dof}" + (f">{threshold:g}" if threshold != LEAD_MIN else "")
    canonical += f"@{participation:g}" if participation != PARTICIPATION_MIN else ""
    return MlrfRule(
        canonical, "compliance", mode=model.dof_names.index(dof), threshold=threshold,
        participation=participation,
    )  # fmt: skip


def _rule_number(text: str, value: str, what: str) -> float:
    try:
        return float(value)
    except ValueError:
        raise RuleError(f"rule {text!r}: {what} must be a number; got {value!r}") from None


def _renamed(rule: MlrfRule, name: str) -> MlrfRule:
    return dataclasses.replace(rule, name=name)


def nominal_clusters(frequencies_hz) -> tuple[int, ...]:
    """Cluster id of each mode (ascending frequencies): neighbours closer than
    ``TRACK_CLUSTER_RTOL`` (relative) share one, chained."""
    f = np.asarray(frequencies_hz, dtype=float)
    gaps = np.abs(np.diff(f)) / np.maximum(np.abs(f[1:]), np.finfo(float).tiny)
    return tuple(int(c) for c in np.concatenate([[0], np.cumsum(gaps >= TRACK_CLUSTER_RTOL)]))
