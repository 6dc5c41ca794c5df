"""Local MLRF sensitivities: autodiff gradients vs central differences, elasticity identities."""

from __future__ import annotations

import pytest

from jaxvib.analysis.local import DEFAULT_REL_STEP, local_sensitivity
from jaxvib.mlrf import DEFAULT_RULE
from jaxvib.models import HOWITZER
from jaxvib.report.tornado import tornado_chart


@pytest.fixture(scope="module")
def appendix():
    """The appendix design, paper formulation, default rule, with the FD column."""
    pset = HOWITZER.reference_parameters()
    return pset, local_sensitivity(HOWITZER, pset, formulation="paper", rule=DEFAULT_RULE, fd=True)


def test_selected_mode_is_nearly_degenerate_here(appendix):
    # the reason this design is a hard FD test: the selected mode (10.908 Hz) and its
    # neighbour are 1.4e-4 apart relative (the back/middle tyre modes with K_SM = K_SB)
    _, res = appendix
    assert res.mlrf_hz == pytest.approx(10.908, abs=1e-3)
    assert res.neighbour_gap < 5e-4


def test_gradients_match_central_differences(appendix):
    """rel 1e-5 where the derivative is resolvable; absolute elsewhere.

    With delta = 1e-5 the measured truncation error is <= 6e-9 relative (K_SB, the spring
    that couples the near-degenerate pair) and the FD rounding error of an elasticity is
    ~ eps_eig / delta ~ 1e-15 / 1e-5 = 1e-10; parameters the mode does not feel (|e| ~ 1e-29
    by autodiff) must then show |FD elasticity| < 1e-8, i.e. FD also sees nothing."""
    pset, res = appendix
    assert res.rel_step == DEFAULT_REL_STEP
    assert len(res.rows) == len(pset.values)
    strong = [r for r in res.rows if abs(r.elasticity) > 1e-6]
    assert {r.name for r in strong} >= {"m_t", "K_t", "K_SM", "K_SB"}
    for r in res.rows:
        assert not r.fd_mode_switched, r.name
        if abs(r.elasticity) > 1e-6:
            assert r.fd_rel_error < 1e-5, (r.name, r.gradient, r.fd_gradient)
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
    assert obj["parameters"][0]["fd_rel_error"] < 1e-5
    assert obj["mlrf_mode"] == res.mlrf_mode + 1
    path = tornado_chart(res, tmp_path / "t.png", top=8)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
