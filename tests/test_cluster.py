"""Derivatives at a repeated eigenvalue (issue 9.4): K_SF = K_SM = K_SB makes the rear
wheel-hop twist modes three-fold degenerate. Tolerances come from error estimates: two step
sizes (the difference of the two finite differences bounds the truncation error of the finer
one) plus the round-off bound eps * lambda_max / h (reference_matrices.roundoff_hz)."""

from __future__ import annotations

import numpy as np
import pytest
import reference_matrices as ref

from jaxvib.evaluate import BatchEvaluator, analyse
from jaxvib.study import default_study

FORMULATION = "paper"
pytestmark = pytest.mark.slow  # one compile of the 88-input gradient (~10 s)
NAMES = ("K_SF", "K_SM", "m_t", "zeta_tF")


@pytest.fixture(scope="module")
def degenerate(model, nominal):
    p = dict(nominal, K_SF=nominal["K_SM"])
    assert p["K_SM"] == p["K_SB"]
    return p, analyse(model, p, formulation=FORMULATION, rule="paper-number", gradient=True)


def _one_sided(p, name, h, idx, f0):
    f = ref.frequencies(dict(p, **{name: p[name] + h}), FORMULATION)[list(idx)]
    return np.sort((f - f0) / h)


def test_degenerate_cluster_is_flagged(model, degenerate):
    p, report = degenerate
    assert report.cluster_size == 3 and report.cluster is not None
    assert report.cluster.size == 3 and report.gap < 1e-12
    # never a basis-dependent plain gradient: the reported gradient is the cluster mean's,
    # within the round-off of two evaluations of sum_j x_j^T (dK - lambda_j dM) x_j / c (the
    # batch from the energies with each member's lambda_j, the report from dM, dK with the
    # cluster mean): a dot product's error bound gamma_n on the sum of |terms|, plus the
    # spread of lambda_j inside the cluster
    from jaxvib.evaluate import compiled_batch

    evaluate = compiled_batch(
        model, formulation=FORMULATION, rule="paper-number", inputs={k: {k: 0.0} for k in p},
        n_frequencies=model.n_dof, gradients=True, nominal=model.reference_parameters().values,
        details=True,
    )  # fmt: skip
    dmass, dstiffness = evaluate.matrix_derivatives(p, p)
    x = np.abs(report.shapes[:, list(report.cluster.members)])
    lam_j = (2 * np.pi * report.frequencies_hz[list(report.cluster.members)]) ** 2
    lam = lam_j.mean()
    to_hz = 1.0 / (8 * np.pi**2 * report.mlrf_hz)
    n, c = model.n_dof, report.cluster.size
    for name in ("K_SF", "K_SM", "m_t"):
        dk, dm = np.abs(dstiffness[name]), np.abs(dmass[name])
        terms = np.sum(x * ((dk + lam * dm) @ x)) / c * to_hz
        spread = np.max(np.abs(lam_j - lam)) * np.sum(x * (dm @ x)) / c * to_hz
        eps = np.finfo(float).eps
        bound = 2 * (n + 2) * eps * terms + spread + eps * abs(report.gradient[name])
        diff = abs(report.gradient[name] - report.cluster.mean_gradient[name])
        assert diff <= bound, (name, diff, bound)


@pytest.mark.parametrize("name", NAMES)
def test_directional_derivatives_match_one_sided_differences(degenerate, name):
    p, report = degenerate
    c = report.cluster
    idx = c.members
    f0 = float(np.mean(ref.frequencies(p, FORMULATION)[list(idx)]))
    h = 1e-4 * p[name]
    coarse, fine = _one_sided(p, name, h, idx, f0), _one_sided(p, name, h / 2, idx, f0)
    bound = np.abs(coarse - fine) + 2 * ref.roundoff_hz(p, FORMULATION, f0) / (h / 2)
    mu = np.asarray(c.directional_derivatives[name])
    assert np.all(np.abs(mu - fine) <= 2 * bound), (name, mu, fine, bound)
    np.testing.assert_allclose(c.mean_gradient[name], np.mean(mu), rtol=1e-9, atol=1e-300)


def test_one_sided_derivatives_of_the_mlrf_follow_the_rule(model, degenerate):
    """The repro: dMLRF/dK_SF from the right and from the left are two different branches."""
    p, report = degenerate
    f0 = report.mlrf_hz
    for sign, side in ((1.0, report.cluster.right), (-1.0, report.cluster.left)):
        fd = []
        for h in (1e-4 * p["K_SF"], 0.5e-4 * p["K_SF"]):
            q = dict(p, K_SF=p["K_SF"] + sign * h)
            moved = analyse(model, q, formulation=FORMULATION, rule="paper-number")
            fd.append((moved.mlrf_hz - f0) / (sign * h))
        bound = abs(fd[0] - fd[1]) + 2 * ref.roundoff_hz(p, FORMULATION, f0) / (0.5e-4 * p["K_SF"])
        assert abs(side["K_SF"] - fd[1]) <= 2 * bound, (sign, side["K_SF"], fd)
    assert report.cluster.right["K_SF"] != pytest.approx(report.cluster.left["K_SF"])


def test_central_differences_away_from_the_degeneracy(model, degenerate):
    p, _ = degenerate
    q = dict(p, K_SF=p["K_SF"] * (1 + 1e-3))
    report = analyse(model, q, formulation=FORMULATION, rule="paper-number", gradient=True)
    assert report.cluster_size == 1 and report.cluster is None
    index = report.mlrf_mode
    for name in NAMES:
        fd = []
        for h in (1e-7 * q[name], 0.5e-7 * q[name]):
            up = ref.frequencies(dict(q, **{name: q[name] + h}), FORMULATION)[index]
            down = ref.frequencies(dict(q, **{name: q[name] - h}), FORMULATION)[index]
            fd.append((up - down) / (2 * h))
        rounding = ref.roundoff_hz(q, FORMULATION, report.mlrf_hz) / (0.5e-7 * q[name])
        bound = abs(fd[0] - fd[1]) + rounding
        assert abs(report.gradient[name] - fd[1]) <= 2 * bound, (name, report.gradient[name], fd)


def test_batch_gives_the_cluster_mean_gradient_and_flags_it(model, nominal):
    base = default_study()
    study = base.replace(
        n_samples=2, chunk_size=2, gradients=True, rule="paper-number", formulation=FORMULATION,
        parameters=dict(base.parameters, K_SF=nominal["K_SM"]),
    )  # fmt: skip
    x = {v.name: np.full(2, float(nominal.get(v.name, v.mean()))) for v in study.varied}
    x["K_S"][:] = [nominal["K_SM"], nominal["K_SM"] * 1.3]
    out = BatchEvaluator(study)(x)
    assert out["mlrf_cluster"].tolist() == [3, 1]
    p = dict(study.parameters)
    for v in study.varied:
        for target, offset in dict(v.targets).items():
            p[target] = x[v.name][0] + offset
    report = analyse(model, p, formulation=FORMULATION, rule="paper-number", gradient=True)
    mean = report.cluster.mean_gradient
    np.testing.assert_allclose(
        out.gradient_of(["K_S"])[0, 0], mean["K_SM"] + mean["K_SB"], rtol=1e-8
    )
