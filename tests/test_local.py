"""Local MLRF sensitivities: autodiff gradients vs central differences, elasticity identities."""

from __future__ import annotations

import numpy as np
import pytest

from jaxvib.analysis.local import local_sensitivity
from jaxvib.models import HOWITZER
from jaxvib.report.tornado import tornado_chart

pytestmark = pytest.mark.slow  # every test here runs the FD check of all 88 parameters


@pytest.fixture(scope="module")
def appendix():
    """The appendix design, paper formulation, default rule, with the FD column."""
    pset = HOWITZER.reference_parameters()
    res = local_sensitivity(HOWITZER, pset, formulation="paper", rule="paper-number", fd=True)
    return pset, res


def fd_tolerance(res, row, coarse) -> float:
    """Error bound of the central difference of ``row``, relative to its gradient.

    Round-off: each eigenvalue carries ~ eps lambda_max, i.e. the selected frequency
    eps f_max^2 / (2 f) Hz, so the difference quotient is off by about
    eps (f_max / f)^2 / (2 delta |e|) relative (delta the relative step, e the elasticity);
    truncation: Richardson's estimate |FD(h) - FD(2h)| / 3 from a second step size. Both
    with a factor 10 of headroom for the constants the estimates leave out."""
    eps = np.finfo(np.float64).eps
    f, f_max = res.mlrf_hz, max(res.frequencies_hz)
    roundoff = eps * (f_max / f) ** 2 / (2 * res.rel_step * abs(row.elasticity))
    truncation = abs(row.fd_gradient - coarse.fd_gradient) / 3 / abs(row.gradient)
    return 10 * (roundoff + truncation)


@pytest.fixture(scope="module")
def coarse(appendix):
    """The same FD check with twice the step (for the truncation estimate)."""
    pset, _ = appendix
    res = local_sensitivity(
        HOWITZER,
        pset,
        formulation="paper",
        rule="paper-number",
        fd=True,
        rel_step=2 * HOWITZER.fd_rel_step,
    )
    return {r.name: r for r in res.rows}


def test_selected_mode_is_nearly_degenerate_here(appendix):
    # the reason this design is a hard FD test: the selected mode (10.908 Hz) and its
    # neighbour are 1.4e-4 apart relative (the back/middle tyre modes with K_SM = K_SB)
    _, res = appendix
    assert res.mlrf_hz == pytest.approx(10.908, abs=1e-3)
    assert res.neighbour_gap < 5e-4


def test_gradients_match_central_differences(appendix, coarse):
    """Relative to a derived error bound (:func:`fd_tolerance`) where the derivative is
    resolvable; absolute elsewhere: the FD rounding error of an elasticity is
    ~ eps (f_max / f)^2 / delta ~ 1e-10 here, so parameters the mode does not feel (|e| ~ 1e-29
    by autodiff) must show |FD elasticity| < 1e-8, i.e. FD also sees nothing."""
    pset, res = appendix
    assert res.rel_step == HOWITZER.fd_rel_step
    assert len(res.rows) == len(pset.values)
    strong = [r for r in res.rows if abs(r.elasticity) > 1e-6]
    assert {r.name for r in strong} >= {"m_t", "K_t", "K_SM", "K_SB"}
    for r in res.rows:
        assert not r.fd_mode_switched, r.name
        if abs(r.elasticity) > 1e-6:
            tol = fd_tolerance(res, r, coarse[r.name])
            assert r.fd_rel_error < tol, (r.name, r.gradient, r.fd_gradient, tol)
        else:
            fd_elasticity = r.fd_gradient * r.value / res.mlrf_hz
            assert abs(fd_elasticity - r.elasticity) < 1e-8, (r.name, fd_elasticity)


def test_elasticities_obey_homogeneity(appendix):
    """omega^2 is an eigenvalue of (K, M): homogeneous of degree 1 in every stiffness and -1
    in every mass and inertia together, so the MLRF's elasticities sum to +1/2 over the
    stiffnesses and to -1/2 over masses and inertias (Euler; independent of autodiff)."""
    pset, res = appendix
    kinds = {n: s.kind for n, s in pset.specs.items()}
    stiff = sum(r.elasticity for r in res.rows if kinds[r.name] == "stiffness")
    inert = sum(r.elasticity for r in res.rows if kinds[r.name] in ("mass", "inertia"))
    assert stiff == pytest.approx(0.5, abs=1e-10)
    assert inert == pytest.approx(-0.5, abs=1e-10)
    ranked = [abs(r.elasticity) for r in res.rows]
    assert ranked == sorted(ranked, reverse=True)
    assert res.rows[0].name == "m_t" and res.rows[0].elasticity == pytest.approx(-0.5, abs=1e-6)


def test_to_dict_and_tornado(appendix, tmp_path):
    _, res = appendix
    obj = res.to_dict(top=5)
    assert [p["rank"] for p in obj["parameters"]] == [1, 2, 3, 4, 5]
    assert obj["parameters"][0]["fd_rel_error"] == res.rows[0].fd_rel_error
    assert obj["mlrf_mode"] == res.mlrf_mode + 1
    path = tornado_chart(res, tmp_path / "t.png", top=8)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
