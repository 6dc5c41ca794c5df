"""The 4-DOF half-car model against an independent numpy construction and closed forms."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg as sla
from reference_matrices import halfcar_matrices
from typer.testing import CliRunner

from jaxvib import mass_stiffness
from jaxvib.cli import app
from jaxvib.evaluate import BatchEvaluator, analyse
from jaxvib.models import get_model
from jaxvib.status import usable
from jaxvib.study import default_study


@pytest.fixture(scope="module")
def car():
    return get_model("halfcar")


@pytest.fixture(scope="module")
def values(car):
    return dict(car.reference_parameters().values)


def test_matrices_and_frequencies_equal_independent_construction(car, values):
    m, k = (np.asarray(a) for a in mass_stiffness(car, values, formulation="absolute"))
    m_ref, k_ref = halfcar_matrices(values)
    np.testing.assert_allclose(m, m_ref, rtol=1e-15)
    np.testing.assert_allclose(k, k_ref, rtol=1e-15, atol=1e-15 * np.abs(k_ref).max())
    w = sla.eigh(k_ref, m_ref, eigvals_only=True)
    report = analyse(car, values, formulation="absolute", rule="lowest")
    # backward-stable solve: eigenvalue error <= c n eps lambda_max, in Hz d f = d lam / (8 pi^2 f)
    f_ref = np.sqrt(w) / (2 * np.pi)
    tol = 16 * 4 * np.finfo(float).eps * w.max() / (8 * np.pi**2 * f_ref)
    assert np.all(np.abs(report.frequencies_hz - f_ref) <= tol)
    assert report.labels[:2] == ["body bounce", "body pitch"]


def test_an_unknown_formulation_is_refused_by_the_model_check(car, values):
    """The base Model's check is the one owner: the half-car's energies do not restate it."""
    with pytest.raises(ValueError, match="model 'halfcar': formulation must be one of absolute"):
        mass_stiffness(car, values, formulation="paper")
    with pytest.raises(ValueError, match="formulation must be one of absolute; got 'paper'"):
        analyse(car, values, formulation="paper", rule="lowest")


def test_decoupled_closed_form_with_nearly_rigid_tyres(car, values):
    """a k_f = b k_r decouples bounce and pitch; tyres 1e6 x stiffer than the suspension
    leave the body frequencies within O(k_s / k_t) of the rigid-tyre closed form."""
    p = dict(values, k_r=values["k_f"] * values["a"] / values["b"])
    ratio = 1e6
    p["k_tf"] = p["k_tr"] = ratio * p["k_f"]
    report = analyse(car, p, formulation="absolute", rule="lowest")
    bounce = np.sqrt((p["k_f"] + p["k_r"]) / p["m_b"]) / (2 * np.pi)
    pitch = np.sqrt((p["k_f"] * p["a"] ** 2 + p["k_r"] * p["b"] ** 2) / p["I_b"]) / (2 * np.pi)
    np.testing.assert_allclose(np.sort(report.frequencies_hz[:2]), np.sort([bounce, pitch]),
                               rtol=10 / ratio)  # fmt: skip
    i = report.labels.index("body pitch")
    assert report.dof_shares[car.dof_names.index("y_b"), i] < 10 / ratio


@pytest.mark.slow
def test_presets_and_default_study_run(car):
    study = default_study("halfcar").replace(n_samples=256, chunk_size=256)
    x = study.sample_inputs(0, 256)
    out = BatchEvaluator(study)(x)
    assert np.all(usable(out["status"]))
    # the pitch study selects a body mode, the pitch one: the body's two modes mix where
    # k_f a != k_r b, and the mode storing most of the pitch compliance leads in pitch
    # energy in >= 90 % of rows (the 0.2 MAC rule: 57 % here)
    assert set(out["mlrf_mode"]) <= {0, 1}
    assert np.mean(out["mlrf_label"] == "body pitch") >= 0.9
    bounce = BatchEvaluator(study.replace(rule="body-bounce"))(x)
    assert np.mean(bounce["mlrf_label"] == "body bounce") >= 0.9
    assert np.all(np.isfinite(out.gradient_of(["k_t"])))
    assert np.all(out["mlrf_frame_share"] > 0.5)


@pytest.mark.slow
def test_modes_cli_on_the_halfcar():
    runner = CliRunner()
    result = runner.invoke(app, ["modes", "--model", "halfcar", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["model"] == "halfcar" and out["formulation"] == "absolute"
    assert len(out["frequencies_hz"]) == 4 and out["mlrf_label"] == "body pitch"
    assert out["rule_name"] == "body-pitch"
    table = runner.invoke(app, ["modes", "--model", "halfcar", "-s", "k_f=50000"])
    assert table.exit_code == 0 and "halfcar, formulation 'absolute': 4 modes" in table.output
