"""``mac`` tracking beyond the compiled match: the linear assignment and the continuation.

The compiled evaluator (:func:`jaxvib.core.selection.select_mode`) assigns every sample mode
to its best reference cluster; where that is not a feasible one-to-one assignment, or the
match is weak, the sample comes here:

1. the optimal assignment of the (clusters x modes) summed-MAC matrix, each cluster's row
   repeated as often as it has members (``scipy.optimize.linear_sum_assignment``);
2. if that match is still below :data:`jaxvib.core.mlrf.TRACK_MAC_MIN` /
   :data:`~jaxvib.core.mlrf.TRACK_MARGIN_MIN`: continuation, stepping the inputs from the nominal
   design to the sample in :data:`~jaxvib.core.mlrf.CONTINUATION_STEPS` equal increments and
   re-tracking the target cluster's subspace at each step against the previous step's (the
   step's modes with the largest summed MAC take the cluster).

A sample that neither resolves stays AMBIGUOUS.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxvib.core.mlrf import (
    CONTINUATION_STEPS,
    TRACK_MAC_MIN,
    TRACK_MARGIN_MIN,
    MlrfRule,
)
from jaxvib.core.modal import assemble_and_solve
from jaxvib.core.selection import fixed_order_matmul
from jaxvib.evaluate.devices import Mapped, fetch
from jaxvib.evaluate.pieces import padded, run, trim
from jaxvib.models import apply_inputs, input_value
from jaxvib.status import Status

# Continuation paths per compiled call (each path solves CONTINUATION_STEPS designs).
PATH_BATCH = 128


def _confident(mac, margin):
    """Elementwise: the match passes both thresholds (works on scalars and arrays)."""
    return (np.asarray(mac) >= TRACK_MAC_MIN) & (np.asarray(margin) >= TRACK_MARGIN_MIN)


def assignment_members(rule: MlrfRule, scores: np.ndarray) -> np.ndarray:
    """Bool (n,): the sample modes the optimal one-to-one assignment gives the target's
    cluster; ``scores`` is one sample's (r, n) summed-MAC matrix."""
    rows = np.repeat(np.arange(scores.shape[0]), rule.cluster_sizes)
    from scipy.optimize import linear_sum_assignment  # scipy.optimize: heavy, mac rules only

    _, cols = linear_sum_assignment(-scores[rows])
    return np.isin(np.arange(scores.shape[1]), cols[rows == rule.clusters[rule.target]])


def batch_members(rule: MlrfRule, scores: np.ndarray, injective: np.ndarray) -> np.ndarray:
    """Bool (k, n): :func:`assignment_members` of each of k samples ((k, r, n) ``scores``).

    Where the per-mode best clusters already fill every cluster (``injective``) each mode
    has its column maximum, so that assignment is optimal and is read off the argmax;
    ``linear_sum_assignment`` runs only on the other samples.
    """
    target = rule.clusters[rule.target]
    members = np.argmax(scores, axis=1) == target
    for s in np.flatnonzero(~np.asarray(injective, dtype=bool)):
        members[s] = assignment_members(rule, scores[s])
    return members


def pick_rows(rule: MlrfRule, scores: np.ndarray, members: np.ndarray):
    """(index, mac, margin) per sample: :func:`jaxvib.core.selection.pick_in_cluster` over
    k rows."""
    row = scores[:, rule.clusters[rule.target]]
    size = rule.cluster_sizes[rule.clusters[rule.target]]
    order = np.cumsum(members, axis=1) - 1
    index = np.argmax(members & (order == rule.rank), axis=1).astype(np.int32)
    mac = np.sum(np.where(members, row, 0.0), axis=1) / size
    margin = np.min(np.where(members, row, np.inf), axis=1) - np.max(
        np.where(members, -np.inf, row), axis=1
    )
    return index, mac, margin


def path_start(rule: MlrfRule) -> np.ndarray:
    """The nominal reference columns of the target's cluster (n_dof, size): where every
    continuation path starts."""
    members = np.asarray(rule.clusters) == rule.clusters[rule.target]
    return np.asarray(rule.reference)[:, members]


def path_times() -> np.ndarray:
    """The continuation's steps t = 1/steps .. 1 (x_nominal + t (x - x_nominal))."""
    return np.arange(1, CONTINUATION_STEPS + 1) / CONTINUATION_STEPS


def follow_step(rule: MlrfRule, solve, x_nominal: Mapping, x: Mapping, ref, t):
    """One continuation step of ONE path; pure JAX (jit- and vmap-able).

    Solves the design x_nominal + t (x - x_nominal) (``solve(design) -> (shapes, M)``) and
    gives the target cluster's subspace there: the ``size`` modes with the largest summed MAC
    against ``ref`` (the previous step's columns, :func:`path_start` at the first). Returns
    (those columns, the target's index among them, their mean MAC, the margin to the best
    mode outside); a path's result is that of its last step (t = 1). The products are
    :func:`jaxvib.core.selection.fixed_order_matmul`, so a path does not depend on the batch or the
    executor. One compiled step, called once per t with the columns kept on the device: a
    step compiles faster than a scan over all the steps, and no step's shapes or mass matrix
    go to the host.
    """
    design = {n: x_nominal[n] + t * (x[n] - x_nominal[n]) for n in x}
    shapes, m = solve(design)
    n, size = shapes.shape[1], ref.shape[1]
    mref = fixed_order_matmul(m, ref)  # (n_dof, size)
    den = jnp.sum(ref * mref, axis=0)
    score = jnp.sum(fixed_order_matmul(mref.T, shapes) ** 2 / den[:, None], axis=0)
    chosen = jnp.sort(jax.lax.top_k(score, size)[1])
    inside = jnp.zeros(n, dtype=bool).at[chosen].set(True)
    top = score[chosen]
    rest = jnp.max(jnp.where(inside, -jnp.inf, score)) if size < n else 0.0
    index = chosen[rule.rank].astype(jnp.int32)
    return shapes[:, chosen], index, jnp.mean(top), jnp.min(top) - rest


def resolve(rule: MlrfRule, scores: np.ndarray, follow_paths, x, injective=None):
    """For ambiguous samples: (index (k,), mac (k,), margin (k,), resolved (k,) bool).

    ``scores`` (k, r, n) from the compiled evaluator and ``injective`` (k,) its
    ``track_injective`` (None: run the assignment on every sample);
    ``follow_paths(xb) -> (index, mac, margin)`` follows the paths (:func:`follow_step` at
    each of :func:`path_times`) from the nominal design to each of a batch of input designs;
    ``x`` the inputs at the k samples.
    """
    k = scores.shape[0]
    injective = np.zeros(k, dtype=bool) if injective is None else injective
    members = batch_members(rule, scores, injective)
    index, mac, margin = pick_rows(rule, scores, members)
    resolved = _confident(mac, margin)
    todo = np.flatnonzero(~resolved)
    if todo.size:
        index[todo], mac[todo], margin[todo] = follow_paths({n: v[todo] for n, v in x.items()})
        resolved[todo] = _confident(mac[todo], margin[todo])
    return index, mac, margin, resolved


class MacTracking:
    """The host stage of a ``mac`` rule's compiled batch: the assignment (:func:`resolve`) and
    the compiled continuation (:func:`follow_step`) of its AMBIGUOUS rows."""

    def __init__(self, batch, nominal: Mapping[str, float]):
        self.batch = batch  # the jaxvib.evaluate.compiled.CompiledBatch it completes
        self._step = None  # the continuation step, compiled on the first ambiguous row
        # input values at the nominal design (the start of a continuation path)
        self.x_nominal = {n: input_value(t, nominal) for n, t in batch.inputs.items()}

    def follow_step(self):
        """jit(vmap) of :func:`~jaxvib.evaluate.tracking.follow_step` from the nominal
        design: (inputs, previous columns, t, p) -> (columns, index, mac, margin)."""
        if self._step is None:

            def one(xi, ref, t, p):
                def solve(design):
                    m, _, modes = assemble_and_solve(
                        self.batch.model, apply_inputs(self.batch.inputs, design, p),
                        formulation=self.batch.formulation,
                    )  # fmt: skip
                    return modes.shapes, m

                return follow_step(self.batch.rule, solve, self.x_nominal, xi, ref, t)

            self._step = Mapped(one, (0, 0, None, None))
        return self._step

    def follow_paths(self, x: Mapping, p) -> tuple:
        """(index, mac, margin) of continuation paths to the designs ``x``: in pieces of
        PATH_BATCH, each step's columns feeding the next on the device; every piece's steps
        are dispatched before the first result is fetched."""
        fn = self.follow_step()
        p = fn.shared(p)
        start = path_start(self.batch.rule)
        n = len(next(iter(x.values())))
        pending = []
        for lo in range(0, n, PATH_BATCH):
            size = min(PATH_BATCH, n - lo)
            piece = padded({k: v[lo : lo + size] for k, v in x.items()}, PATH_BATCH)
            ref = fn.placed(np.broadcast_to(start, (PATH_BATCH, *start.shape)), PATH_BATCH)
            for t in path_times():
                out = fn(piece, ref, np.float64(t), p)
                ref = out[0]
            pending.append((out[1:], size))  # (index, mac, margin) of the path's last step
        pieces = [trim(fetch(out), size) for out, size in pending]
        return tuple(np.concatenate(parts) for parts in zip(*pieces, strict=True))

    def track(self, raw, x, pj, unsure, mac, margin, batch):
        """Assignment and continuation for the AMBIGUOUS rows; the rows whose chosen mode
        differs from the compiled match are re-evaluated at it (so frequency, label and
        gradient belong to it). A row whose match is confirmed keeps its compiled numbers:
        forcing the same index computes the same values bit for bit."""

        def follow_paths(xb):
            return self.follow_paths(xb, pj)

        sub = {k: v[unsure] for k, v in x.items()}
        raw = dict(raw)
        scores = np.asarray(raw.pop("track_scores"))  # the AMBIGUOUS rows' only (pieces.collect)
        injective = np.asarray(raw.pop("track_injective"), dtype=bool)[unsure]
        rule = self.batch.rule
        index, mac_u, margin_u, resolved = resolve(rule, scores, follow_paths, sub, injective)
        raw = jax.tree_util.tree_map(lambda a: np.asarray(a).copy(), raw)
        status = np.asarray(raw["status"], dtype=np.int8).copy()
        # the compiled pass flags AMBIGUOUS only where the solve is fine and stable at its
        # match, so the confirmed rows are OK
        status[unsure] = Status.OK
        moved = np.flatnonzero(index != raw["mlrf_mode"][unsure])
        if moved.size:
            rows = unsure[moved]
            sub_rows = {k: v[rows] for k, v in x.items()}
            redo = run(self.batch.program, sub_rows, pj, batch, index[moved])
            del redo["track_scores"], redo["track_injective"]

            def put(full, part):
                full[rows] = part

            jax.tree_util.tree_map(put, raw, redo)
            status[rows] = redo["status"]
        status[unsure[(status[unsure] == Status.OK) & ~resolved]] = Status.AMBIGUOUS
        mac[unsure], margin[unsure] = mac_u, margin_u
        return raw, status, mac, margin
