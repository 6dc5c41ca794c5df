"""The derivatives of a repeated eigenvalue are exact zeros where they are round-off: a slope
along a parameter that does not reach the cluster's modes is the rounding of eigenvector
entries that vanish in exact arithmetic (numbers like 1e-32 before), and it is given as 0; a
small slope of a parameter that does reach them is kept (numpy only, no solve of the model)."""

from __future__ import annotations

import numpy as np

from jaxvib.core.modal import roundoff_tolerance
from jaxvib.evaluate.cluster import cluster_derivatives


def _rotated_problem():
    """M = I, K = Q diag(l) Q^T with a random rotation Q: LAPACK's eigenvectors carry
    round-off in every entry, as a model's do. Modes 0 and 1 form a two-fold cluster."""
    q, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(5, 5)))
    lam = (2 * np.pi * np.array([2.0, 2.0, 3.0, 5.0, 7.0])) ** 2
    k = q @ np.diag(lam) @ q.T
    eigenvalues, shapes = np.linalg.eigh(0.5 * (k + k.T))
    e = np.eye(5)
    outside = q @ (np.outer(e[2], e[3]) + np.outer(e[3], e[2])) @ q.T  # only modes 2, 3
    inside = q @ np.outer(e[0], e[0]) @ q.T  # one direction of the cluster
    dstiffness = {"outside": 1e6 * outside, "inside": inside, "tiny": 1e-9 * inside}
    dmass = {name: np.zeros((5, 5)) for name in dstiffness}
    return eigenvalues, shapes, dmass, dstiffness


def test_round_off_slopes_are_exact_zeros_and_real_ones_stay():
    eigenvalues, shapes, dmass, dstiffness = _rotated_problem()
    freqs = np.sqrt(eigenvalues) / (2 * np.pi)
    members = np.array([True, True, False, False, False])
    c = cluster_derivatives(
        freqs, eigenvalues, shapes, members, 0, dmass, dstiffness, pick=lambda s: 0
    )
    assert c.size == 2 and c.members == (0, 1)
    to_hz = 1.0 / (8 * np.pi**2 * freqs[0])
    # without the bound these are x^T dK x of rounded eigenvectors: ~1e-13 here, not 0
    raw = shapes[:, :2].T @ dstiffness["outside"] @ shapes[:, :2]
    assert 0 < np.max(np.abs(raw)) * to_hz <= c.roundoff["outside"]
    assert c.directional_derivatives["outside"] == (0.0, 0.0)
    assert c.right["outside"] == c.left["outside"] == c.mean_gradient["outside"] == 0.0
    # a parameter that reaches one direction of the cluster: slopes 0 and 1 (in Hz per unit)
    assert c.directional_derivatives["inside"][0] == 0.0
    np.testing.assert_allclose(c.directional_derivatives["inside"][1], to_hz, rtol=1e-12)
    np.testing.assert_allclose(c.mean_gradient["inside"], to_hz / 2, rtol=1e-12)
    # the bound is the round-off of the parameter's own derivative, not an absolute floor
    np.testing.assert_allclose(c.directional_derivatives["tiny"][1], 1e-9 * to_hz, rtol=1e-6)
    scale = roundoff_tolerance(5) * np.linalg.norm(shapes[:, :2], 2) ** 2 * to_hz
    np.testing.assert_allclose(
        c.roundoff["inside"], scale * np.linalg.norm(dstiffness["inside"], 2)
    )
