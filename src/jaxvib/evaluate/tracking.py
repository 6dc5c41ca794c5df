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
    pick_in_cluster,
)


def _confident(mac: float, margin: float) -> bool:
    return mac >= TRACK_MAC_MIN and margin >= TRACK_MARGIN_MIN


def assignment_members(rule: MlrfRule, scores: np.ndarray) -> np.ndarray:
    """Bool (n,): the sample modes the optimal one-to-one assignment gives the target's
    cluster; ``scores`` is one sample's (r, n) summed-MAC matrix."""
    rows = np.repeat(np.arange(scores.shape[0]), rule.cluster_sizes)
    _, cols = linear_sum_assignment(-scores[rows])
    return np.isin(np.arange(scores.shape[1]), cols[rows == rule.clusters[rule.target]])


def continuation(rule: MlrfRule, shapes: np.ndarray, masses: np.ndarray):
    """(index, mac, margin) by stepping along one path; ``shapes`` (steps, n_dof, n) and
    ``masses`` (steps, n_dof, n_dof) of the designs at t = 1/steps .. 1."""
    reference = np.asarray(rule.reference)
    members = np.asarray(rule.clusters) == rule.clusters[rule.target]
    ref = reference[:, members]
    size = ref.shape[1]
    for x, m in zip(shapes, masses, strict=True):
        mref = m @ ref
        score = np.sum((mref.T @ x) ** 2 / np.sum(ref * mref, axis=0)[:, None], axis=0)
        chosen = np.sort(np.argsort(-score)[:size])
        inside = np.isin(np.arange(score.size), chosen)
        mac = float(score[chosen].mean())
        margin = float(score[chosen].min() - (score[~inside].max() if (~inside).any() else 0.0))
        ref = x[:, chosen]
    return int(chosen[rule.rank]), mac, margin


def resolve(rule: MlrfRule, scores: np.ndarray, path_modes, x_nominal, x) -> tuple:
    """For ambiguous samples: (index (k,), mac (k,), margin (k,), resolved (k,) bool).

    ``scores`` (k, r, n) from the compiled evaluator; ``path_modes(xb) -> (shapes, masses)``
    solves a batch of input designs; ``x_nominal``/``x`` the inputs at the nominal design and
    at the k samples.
    """
    k = scores.shape[0]
    index = np.zeros(k, dtype=np.int32)
    mac = np.zeros(k)
    margin = np.zeros(k)
    for s in range(k):
        members = assignment_members(rule, scores[s])
        i, a, b = pick_in_cluster(rule, scores[s], members, xp=np)
        index[s], mac[s], margin[s] = int(i), float(a), float(b)
    resolved = np.array([_confident(a, b) for a, b in zip(mac, margin, strict=True)], bool)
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
        for j, s in enumerate(todo):
            i, a, b = continuation(rule, shapes[j], masses[j])
            index[s], mac[s], margin[s] = i, a, b
            resolved[s] = _confident(a, b)
    return index, mac, margin, resolved
