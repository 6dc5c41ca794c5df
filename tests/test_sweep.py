"""One-at-a-time sweeps (jaxvib.analysis.sweep, ``jaxvib sweep``) against analyse() at the
appendix design and against scipy.linalg.eigh on matrices assembled for the sweep points."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from typer.testing import CliRunner

from jaxvib.analysis.sweep import (
    SweepError,
    check_values,
    compile_sweep,
    resolve_rule,
    run_sweep,
    sweep_values,
)
from jaxvib.analysis.table3 import pearson
from jaxvib.cli import app
from jaxvib.core.assemble import mass_stiffness
from jaxvib.evaluate import analyse
from jaxvib.models import MODELS, get_model
from jaxvib.study import default_study

K_S_VALUES = np.array([5.0e4, 2.1e5, 4.0e5])  # 2.1e5 N/m: the appendix K_SM = K_SB


def scipy_frequencies(model, params, formulation):
    """All natural frequencies (Hz) from scipy's generalized symmetric eigensolver."""
    p = {k: jnp.asarray(float(v), dtype=jnp.float64) for k, v in params.items()}
    m, k = mass_stiffness(model, p, formulation=formulation)
    w2 = scipy.linalg.eigh(np.asarray(k), np.asarray(m), eigvals_only=True)
    return np.sqrt(np.clip(w2, 0.0, None)) / (2 * np.pi)


@pytest.fixture(scope="module")
def k_s_sweep(model, nominal):
    return run_sweep(
        model,
        nominal,
        "K_S",
        K_S_VALUES,
        formulation=model.formulation,
        rule=model.default_preset,
        n_frequencies=6,
    )


def test_table3_inputs_set_their_targets(model, nominal):
    assert model.input_targets("K_S", nominal) == {"K_SM": 0.0, "K_SB": 0.0}
    fp = model.input_targets("zeta_fp", nominal)
    assert fp["zeta_fp"] == 0.0 and fp["zeta_fpB"] == pytest.approx(0.0, abs=1e-12)
    assert fp["zeta_fpF"] == pytest.approx(3.12 - 2.26, abs=1e-12)
    assert model.input_targets("m_dv", nominal) == {"m_dv": 0.0}
    with pytest.raises(ValueError, match="nope"):
        model.input_targets("nope", nominal)
    with pytest.raises(SweepError, match="sweep input 'nope'"):
        run_sweep(model, nominal, "nope", [1.0])


@pytest.mark.slow
def test_sweep_at_baseline_equals_analyse(model, nominal, k_s_sweep):
    rule = resolve_rule(model, model.default_preset)
    report = analyse(model, nominal, formulation=model.formulation, rule=rule)
    i = 1  # K_S = 2.1e5 is the appendix design
    assert k_s_sweep.mlrf_hz[i] == pytest.approx(report.mlrf_hz, rel=1e-10)
    assert int(k_s_sweep.mlrf_mode[i]) == report.mlrf_mode
    assert k_s_sweep.mlrf_label[i] == report.mlrf_label
    np.testing.assert_allclose(k_s_sweep.frequencies_hz[i], report.frequencies_hz[:6], rtol=1e-10)


@pytest.mark.slow
def test_k_s_sweep_against_scipy(model, nominal, k_s_sweep):
    # eigenvalues span 2.5 .. 7.4e4 rad^2/s^2; float64 Cholesky reduction keeps ~1e-9 relative
    for i in (0, 2):
        p = dict(nominal, K_SM=K_S_VALUES[i], K_SB=K_S_VALUES[i])
        ref = scipy_frequencies(model, p, model.formulation)
        np.testing.assert_allclose(k_s_sweep.frequencies_hz[i], ref[:6], rtol=1e-7)
        assert k_s_sweep.mlrf_hz[i] == pytest.approx(ref[int(k_s_sweep.mlrf_mode[i])], rel=1e-7)
        assert k_s_sweep.status[i] == 0
    # the rear-tyre hop stiffens with the rear springs
    assert k_s_sweep.mlrf_hz[0] < k_s_sweep.mlrf_hz[1] < k_s_sweep.mlrf_hz[2]


@pytest.mark.slow
def test_moved_block_against_scipy(model, nominal):
    values = np.array([0.5, 3.0])
    compiled = compile_sweep(
        model,
        formulation="absolute",
        rule="lowest",
        inputs={"zeta_fp": model.input_targets("zeta_fp", nominal)},
        nominal=nominal,
        n_frequencies=4,
    )
    result = run_sweep(
        model, nominal, "zeta_fp", values, formulation="absolute", rule="lowest", compiled=compiled
    )
    for i, z in enumerate(values):
        p = dict(nominal, zeta_fp=z, zeta_fpB=z, zeta_fpF=z + 0.86)
        ref = scipy_frequencies(model, p, "absolute")
        np.testing.assert_allclose(result.frequencies_hz[i], ref[:4], rtol=1e-7)
        assert result.mlrf_hz[i] == pytest.approx(ref[0], rel=1e-7)
    # the same compiled sweep is reused for new values (one compile per formulation/rule/input)
    again = run_sweep(
        model,
        nominal,
        "zeta_fp",
        values[::-1],
        formulation="absolute",
        rule="lowest",
        compiled=compiled,
    )
    np.testing.assert_allclose(again.mlrf_hz, result.mlrf_hz[::-1], rtol=1e-12)
    # a fresh sweep with the same key comes from the per-process compile cache
    from jaxvib.evaluate import cache_size

    run_sweep(model, nominal, "zeta_fp", [1.0], formulation="absolute", rule="lowest")
    held = cache_size()
    run_sweep(model, nominal, "zeta_fp", [2.0, 2.5], formulation="absolute", rule="lowest")
    assert cache_size() == held


def test_sweep_values_parsing():
    np.testing.assert_allclose(sweep_values("5e3, 5e4,5e5"), [5e3, 5e4, 5e5])
    np.testing.assert_allclose(sweep_values(range_="1:3:3"), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(sweep_values(range_="1e3:1e5:3", log=True), [1e3, 1e4, 1e5])
    for bad in ({"values": "1,x"}, {"range_": "1:2"}, {"range_": "0:2:3", "log": True}, {}):
        with pytest.raises(SweepError):
            sweep_values(**bad)
    with pytest.raises(SweepError):
        sweep_values("1", "1:2:3")


def test_pearson_against_numpy():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=7), rng.normal(size=7)
    assert pearson(a, b) == pytest.approx(np.corrcoef(a, b)[0, 1], rel=1e-12)
    assert np.isnan(pearson(a, np.full(7, 3.0)))  # constant curve: undefined
    assert np.isnan(pearson(a, np.r_[b[:-1], np.nan]))


@pytest.mark.slow
def test_cli_sweep_json_and_file(tmp_path, k_s_sweep):
    out = tmp_path / "sweep.csv"
    result = CliRunner().invoke(
        app,
        [
            "sweep",
            "--param",
            "m_dv",
            "--values",
            "1000,1308",
            "--k",
            "3",
            "--out",
            str(out),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["targets"] == {"m_dv": 0.0} and len(data["rows"]) == 2
    # m_dv = 1308 kg is the appendix design: same MLRF as the K_S sweep's baseline point
    assert data["rows"][1]["mlrf_hz"] == pytest.approx(float(k_s_sweep.mlrf_hz[1]), rel=1e-10)
    import pandas as pd

    frame = pd.read_csv(out)
    assert list(frame["value"]) == [1000.0, 1308.0]
    assert {"mlrf_hz", "mlrf_mode", "mlrf_label", "f1_hz", "f3_hz"} <= set(frame.columns)


def test_cli_sweep_bad_input():
    result = CliRunner().invoke(app, ["sweep", "--param", "nope", "--values", "1"])
    assert result.exit_code == 2 and "nope" in result.output
    result = CliRunner().invoke(app, ["sweep", "--param", "K_t"])
    assert result.exit_code == 2 and "--values" in result.output


def test_sweep_values_are_checked_like_set(model, nominal):
    """One validation path: a value --set refuses is refused by a sweep, for named inputs too."""
    from jaxvib.params import ParameterError

    runner = CliRunner()
    refused = runner.invoke(app, ["modes", "--set", "K_t=-1"])
    assert refused.exit_code == 2
    result = runner.invoke(app, ["sweep", "--param", "K_t", "--values", "-1,2"])
    assert result.exit_code == 2, result.output
    assert "K_t" in result.output and "-1" in result.output and "> 0" in result.output
    with pytest.raises(ParameterError, match="K_SM"):  # K_S sets K_SM and K_SB
        run_sweep(model, nominal, "K_S", [1e5, 0.0], formulation=model.formulation, rule="lowest")
    # a depot moved so far back that a shifted mount distance crosses zero is a signed
    # position, accepted as a study accepts it (the default study reaches zeta_rp = 0.1)
    targets = model.input_targets("zeta_rp", nominal)
    check_values(model, nominal, "zeta_rp", np.array([0.1]), targets)


@pytest.mark.slow
def test_cli_sweep_both_formulations_strict_json(model):
    """-f both gives one block of rows per formulation; a point without a mode is JSON null."""

    def no_constants(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    result = CliRunner().invoke(
        app,
        ["sweep", "--param", "m_dv", "--values", "1000,1308", "-f", "both", "--k", "2", "--json"],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout, parse_constant=no_constants)
    assert data["formulations"] == list(model.formulations)
    assert [r["formulation"] for r in data["rows"]] == [
        f for f in model.formulations for _ in range(2)
    ]
    # a share threshold no mode reaches: no mode, NaN in the library, null in the JSON
    result = CliRunner().invoke(
        app, ["sweep", "--param", "m_dv", "--values", "1000", "-r", "share:K_t_nope>=1"]
    )
    assert result.exit_code == 2  # unknown target: refused, not a traceback
    nan_rule = f"share:{model.bodies[0]}>=1"
    result = CliRunner().invoke(
        app, ["sweep", "--param", "m_dv", "--values", "1000", "-r", nan_rule, "--json"]
    )
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout, parse_constant=no_constants)["rows"]
    assert rows[0]["mlrf_hz"] is None and rows[0]["status"] == "no_mode"


@pytest.mark.slow
def test_model_obeys_the_eigenvalue_bounds(model, nominal, k_s_sweep):
    # the bounds used to judge Table III's rows (table3.eigenvalue_bounds), checked on the model:
    # ordered frequencies rise with a spring, at most like sqrt(k2/k1) ...
    f = k_s_sweep.frequencies_hz
    for i in range(len(K_S_VALUES) - 1):
        ratio = f[i + 1] / f[i]
        assert np.all(ratio >= 1 - 1e-9)
        assert np.all(ratio <= np.sqrt(K_S_VALUES[i + 1] / K_S_VALUES[i]) + 1e-9)
    # ... and fall with a mass, at most like sqrt(m1/m2) (scipy on the assembled matrices)
    m1, m2 = 500.0, 1500.0
    f1 = scipy_frequencies(model, dict(nominal, m_dv=m1), "paper")
    f2 = scipy_frequencies(model, dict(nominal, m_dv=m2), "paper")
    assert np.all(f2 <= f1 * (1 + 1e-9)) and np.all(f2 >= f1 * np.sqrt(m1 / m2) * (1 - 1e-9))


def test_bounds_flag_the_paper_mass_rows():
    from jaxvib.analysis.table3 import eigenvalue_bounds, load_table3
    from jaxvib.models import HOWITZER

    sweeps = load_table3(HOWITZER.reference_data_path("table3"))
    m_rp = eigenvalue_bounds(sweeps["m_rp"]).set_index("from")
    # 654.5 -> 657.7 (+0.5 % mass): 9.94 -> 9.10 Hz, but at most 9.94 * sqrt(654.5/657.7) = 9.916
    assert not m_rp.loc[654.5, "allowed"]
    assert m_rp.loc[654.5, "allowed_low_hz"] == pytest.approx(9.94 * np.sqrt(654.5 / 657.7))
    assert m_rp.loc[226.8, "allowed"]
    assert eigenvalue_bounds(sweeps["zeta_fp"]) is None


@pytest.mark.parametrize("name", sorted(MODELS))
def test_cli_sweep_defaults_fit_every_model(name):
    """Issue 27.5: without --k a sweep reports min(6, n_dof) frequencies of the model it is
    given (the half-car has 4 modes); an explicit --k is still checked against the model."""
    mdl = get_model(name)
    first = default_study(name).varied[0]
    args = ["sweep", "--model", name, "--param", first.name, "--values", repr(first.mean())]
    args.append("--json")
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    row = json.loads(result.stdout)["rows"][0]
    assert sum(key.startswith("f") and key.endswith("_hz") for key in row) == min(6, mdl.n_dof)
    bad = CliRunner().invoke(app, [*args[:-1], "--k", str(mdl.n_dof + 1)])
    assert bad.exit_code != 0 and f"--k must be in 1..{mdl.n_dof}" in bad.output
