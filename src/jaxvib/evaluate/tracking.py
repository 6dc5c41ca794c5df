"""Host side of ``mac`` tracking: the linear assignment and the continuation fallback.

The compiled evaluator (:func:`jaxvib.mlrf.select_mode`) assigns every sample mode to its best
reference cluster; where that is not a feasible one-to-one assignment, or the match is weak,
the sample comes here:

1. the optimal assignment of the (clusters x modes) summed-MAC matrix, each cluster's row
   repeated as often as it has members (``scipy.optimize.linear_sum_assignment``);
2. if that match is still below :data:`jaxvib.mlrf.TRACK_MAC_MIN` /
   :data:`~jaxvib.mlrf.TRACK_MARGIN_MIN`: continuation, stepping the inputs from the nominal
   design to the sample in :data:`~jaxvib.mlrf.CONTINUATION_STEPS` equal increments and
   re-tracking the target cluster's subspace at each step against the previous step's (the
   step's modes with the largest summed MAC take the cluster).

A sample that neither resolves stays AMBIGUOUS.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from jaxvib.mlrf import (
    CONTINUATION_STEPS,
    TRACK_MAC_MIN,
    TRACK_MARGIN_MIN,
    MlrfRule,
)


def _confident(mac, margin):
    """Elementwise: the match passes both thresholds (works on scalars and arrays)."""
    return (np.asarray(mac) >= TRACK_MAC_MIN) & (np.asarray(margin) >= TRACK_MARGIN_MIN)


def assignment_members(rule: MlrfRule, scores: np.ndarray) -> np.ndarray:
    """Bool (n,): the sample modes the optimal one-to-one assignment gives the target's
    cluster; ``scores`` is one sample's (r, n) summed-MAC matrix."""
    rows = np.repeat(np.arange(scores.shape[0]), rule.cluster_sizes)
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
    """(index, mac, margin) per sample, :func:`jaxvib.mlrf.pick_in_cluster` over k rows."""
    row = scores[:, rule.clusters[rule.target]]
    size = rule.cluster_sizes[rule.clusters[rule.target]]
    order = np.cumsum(members, axis=1) - 1
    index = np.argmax(members & (order == rule.rank), axis=1).astype(np.int32)
    mac = np.sum(np.where(members, row, 0.0), axis=1) / size
    margin = np.min(np.where(members, row, np.inf), axis=1) - np.max(
        np.where(members, -np.inf, row), axis=1
    )
    return index, mac, margin


def continuation(rule: MlrfRule, shapes: np.ndarray, masses: np.ndarray):
    """(index, mac, margin) by stepping along k paths at once; ``shapes`` (k, steps, n_dof, n)
    and ``masses`` (k, steps, n_dof, n_dof) of the designs at t = 1/steps .. 1 (a single path
    without the leading k axis gives scalars)."""
    single = shapes.ndim == 3
    if single:
        shapes, masses = shapes[None], masses[None]
    k, n = shapes.shape[0], shapes.shape[-1]
    reference = np.asarray(rule.reference)
    members = np.asarray(rule.clusters) == rule.clusters[rule.target]
    ref = np.broadcast_to(reference[:, members], (k, reference.shape[0], int(members.sum())))
    size = ref.shape[2]
    rows = np.arange(k)[:, None]
    for step in range(shapes.shape[1]):
        x, m = shapes[:, step], masses[:, step]
        mref = m @ ref  # (k, n_dof, size), one gemm per path as in the one-path form
        den = np.sum(ref * mref, axis=1)[:, :, None]
        score = np.sum((np.swapaxes(mref, 1, 2) @ x) ** 2 / den, axis=1)  # (k, n)
        chosen = np.sort(np.argsort(-score, axis=1)[:, :size], axis=1)
        inside = np.zeros((k, n), dtype=bool)
        inside[rows, chosen] = True
        top = score[rows, chosen]
        mac = top.mean(axis=1)
        rest = np.max(np.where(inside, -np.inf, score), axis=1) if size < n else np.zeros(k)
        margin = top.min(axis=1) - rest
        # the chosen columns, laid out as ``x[:, chosen]`` is (column-major), so that each
        # path's gemm is the one-path form's call, bit for bit
        ref = np.swapaxes(np.take_along_axis(np.swapaxes(x, 1, 2), chosen[:, :, None], 1), 1, 2)
    index = chosen[:, rule.rank].astype(np.int32)
    if single:
        return int(index[0]), float(mac[0]), float(margin[0])
    return index, mac, margin


def resolve(rule: MlrfRule, scores: np.ndarray, path_modes, x_nominal, x, injective=None):
    """For ambiguous samples: (index (k,), mac (k,), margin (k,), resolved (k,) bool).

    ``scores`` (k, r, n) from the compiled evaluator and ``injective`` (k,) its
    ``track_injective`` (None: run the assignment on every sample);
    ``path_modes(xb) -> (shapes, masses)`` solves a batch of input designs;
    ``x_nominal``/``x`` the inputs at the nominal design and at the k samples.
    """
    k = scores.shape[0]
    injective = np.zeros(k, dtype=bool) if injective is None else injective
    members = batch_members(rule, scores, injective)
    index, mac, margin = pick_rows(rule, scores, members)
    resolved = _confident(mac, margin)
    todo = np.flatnonzero(~resolved)
    if todo.size:
        t = np.arange(1, CONTINUATION_STEPS + 1) / CONTINUATION_STEPS
        path = {
            n: (x_nominal[n] + t[None, :] * (v[todo, None] - x_nominal[n])).ravel()
            for n, v in x.items()
        }
        shapes, masses = path_modes(path)
        shapes = shapes.reshape(todo.size, CONTINUATION_STEPS, *shapes.shape[1:])
        masses = masses.reshape(todo.size, CONTINUATION_STEPS, *masses.shape[1:])
        index[todo], mac[todo], margin[todo] = continuation(rule, shapes, masses)
        resolved[todo] = _confident(mac[todo], margin[todo])
    return index, mac, margin, resolved
