"""Physically meaningless designs are never ``ok`` (issue 10 item 7), and the evaluator's
diagnostic columns (frame share, gap, cluster, MAC) are present and typed."""

from __future__ import annotations

import numpy as np
import pytest

from jaxvib.core.modal import NotPositiveDefiniteError
from jaxvib.evaluate import BatchEvaluator, analyse, compiled_batch
from jaxvib.status import Status, usable
from jaxvib.study import default_study

N = 256


@pytest.fixture(scope="module")
def study(model):
    return default_study().replace(
        n_samples=N, chunk_size=N, rule=model.presets[model.default_preset].rule
    )


def _check_valid(out):
    ok = usable(out["status"])
    assert np.all(np.isfinite(out["mlrf_hz"][ok])) and np.all(out["mlrf_hz"][ok] > 0)
    assert np.all(out["frequencies_hz"][ok] > 0)  # no unresolved frequency in a usable row
    return ok


@pytest.mark.slow
def test_lognormal_tiny_and_huge_masses_and_tyres_are_flagged(model, nominal, study):
    """m_dv lognormal with sigma 15 (1e-13..1e13 times nominal) and K_t down to 1e-300."""
    rng = np.random.default_rng(7)
    ev = BatchEvaluator(study)
    x = {v.name: np.full(N, float(nominal.get(v.name, v.mean()))) for v in study.varied}
    x["m_dv"] = nominal["m_dv"] * np.exp(15.0 * rng.standard_normal(N))
    out = ev(x)
    ok = _check_valid(out)
    assert np.count_nonzero(out["status"] == Status.MASS_NOT_PD) > 0
    assert ok.sum() > 0
    x["m_dv"][:] = nominal["m_dv"]
    x["K_t"] = 10.0 ** rng.uniform(-300, 6, N)
    out = ev(x)
    _check_valid(out)


@pytest.mark.slow
def test_output_columns_are_typed(study):
    ev = BatchEvaluator(study.replace(n_samples=8, chunk_size=8, gradients=False))
    x = {v.name: v.ppf(np.linspace(0.05, 0.95, 8)) for v in study.varied}
    out = ev(x)
    expect = {
        "mlrf_frame_share": np.float64,
        "mlrf_gap": np.float64,
        "mlrf_cluster": np.int8,
        "mlrf_mac": np.float64,
        "mlrf_mac_margin": np.float64,
    }
    for key, dtype in expect.items():
        assert out[key].dtype == dtype and out[key].shape == (8,), key
    ok = out["status"] == Status.OK
    assert np.all((out["mlrf_frame_share"][ok] >= 0) & (out["mlrf_frame_share"][ok] <= 1 + 1e-12))
    assert np.all(out["mlrf_gap"][ok] > 0) and np.all(out["mlrf_cluster"][ok] >= 1)
    if not study.rule.startswith("mac:"):
        assert np.all(np.isnan(out["mlrf_mac"]))


@pytest.mark.slow
@pytest.mark.parametrize("change", [{"m_dv": 1e-300}, {"m_dv": 1e-30}, {"m_dv": 2.3e19}])
def test_one_mass_verdict_in_every_path(model, nominal, change):
    """A mass matrix singular in float64 is refused by the one-design report and flagged
    mass_not_pd by the batch evaluator: the same criterion (modal.mass_resolved) in both."""
    for formulation in model.formulations:
        with pytest.raises(NotPositiveDefiniteError, match="beyond round-off"):
            analyse(model, dict(nominal, **change), formulation=formulation)
        batch = compiled_batch(
            model, formulation=formulation, rule=model.default_preset,
            inputs={"m_dv": {"m_dv": 0.0}}, n_frequencies=6, gradients=True, nominal=nominal,
        )  # fmt: skip
        out = batch({"m_dv": np.array([change["m_dv"], nominal["m_dv"]])}, nominal)
        assert list(out["status"]) == [Status.MASS_NOT_PD, Status.OK]
        assert np.isnan(out["mlrf_hz"][0]) and np.all(np.isnan(out["frequencies_hz"][0]))


def test_status_codes_are_the_agreed_ones():
    assert (Status.UNSTABLE, Status.AMBIGUOUS) == (4, 5)
    assert Status.UNSTABLE.label == "unstable" and Status.AMBIGUOUS.label == "ambiguous"
