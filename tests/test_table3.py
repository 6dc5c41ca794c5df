"""Table III as data (experiments/table3/data) and the ``jaxvib table3`` re-run."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from jaxvib.analysis.sweep import input_targets
from jaxvib.analysis.table3 import load_table3, table3_inputs
from jaxvib.cli import app
from jaxvib.models import HOWITZER

DATA = HOWITZER.reference_data_path("table3")  # the TOML; the CSV of the same name beside it
REQUIRED = ["sweep", "value", "paper_hz", "jaxvib_hz", "rule", "formulation"]


@pytest.fixture(scope="module")
def sweeps():
    return load_table3(DATA)


def test_table_shape(sweeps):
    assert list(sweeps) == ["suspension", "tyres", "zeta_fp", "zeta_rp", "m_dv", "m_rp"]
    assert [s.values.size for s in sweeps.values()] == [8, 8, 7, 7, 7, 7]
    for s in sweeps.values():
        base = s.paper_hz[s.values == s.baseline]
        assert base.size == 1 and base[0] == pytest.approx(9.94, abs=0.011)  # tyres prints 9.93


def test_units_round_trip(sweeps):
    csv = pd.read_csv(DATA.with_suffix(".csv"))
    for s in sweeps.values():
        printed = csv.loc[csv["sweep"] == s.name, "value"].to_numpy()
        np.testing.assert_allclose(s.from_si(s.values_si()), printed, rtol=1e-12)


@pytest.mark.parametrize(
    ("sweep", "si", "parameter"),
    [
        ("m_dv", 1308.0, "m_dv"),  # 593.3 (printed "lb") * 2.20462 = 1308 kg
        ("m_rp", 1443.0, "m_rp"),
        ("zeta_fp", 2.26, "zeta_fpB"),
        ("zeta_rp", 1.515, "zeta_rpB"),
        ("suspension", 2.4e5, "K_t"),  # swapped against the appendix (MODEL.md)
        ("tyres", 2.1e5, "K_SM"),
    ],
)
def test_baselines_are_the_appendix_values(sweeps, nominal, sweep, si, parameter):
    s = sweeps[sweep]
    assert s.appendix == parameter and nominal[parameter] == si
    # printed with 4 significant digits: half a unit of the last digit is < 1e-4 relative
    assert s.baseline * s.to_si == pytest.approx(si, rel=1e-4)


def test_readings_match_the_input_mechanism(sweeps, model, nominal):
    inputs = table3_inputs(sweeps)
    assert set(inputs) == {"K_S", "K_t", "zeta_fp", "zeta_rp", "m_dv", "m_rp"}
    for name, targets in inputs.items():
        expected = input_targets(name, nominal, model)
        assert set(targets) == set(expected)
        for t, offset in targets.items():
            assert offset == pytest.approx(expected[t], abs=1e-12)
    assert sweeps["suspension"].readings["labelled"].input == "K_S"
    assert sweeps["suspension"].readings["baseline"].input == "K_t"


def test_cli_table3_one_rule(tmp_path, model, nominal, monkeypatch):
    """Works from any directory: the data are the model's package data."""
    from jaxvib.evaluate import analyse

    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(
        app,
        [
            "table3",
            "--out",
            "out",
            "--formulation",
            "paper",
            "--rule",
            "lowest",
        ],
    )
    assert result.exit_code == 0, result.output
    tmp_path = tmp_path / "out"
    res = pd.read_csv(tmp_path / "results.csv")
    assert list(res.columns[:6]) == REQUIRED
    assert len(res) == 8 * 2 + 8 * 2 + 7 * 4  # two readings for each stiffness sweep
    assert set(res["rule"]) == {"lowest"} and set(res["formulation"]) == {"paper"}
    np.testing.assert_allclose(res["rel_err"], res["jaxvib_hz"] / res["paper_hz"] - 1, rtol=1e-5)
    # every baseline row but the (re-labelled) stiffness ones is the appendix design
    lowest = analyse(model, nominal, formulation="paper", rule="lowest").mlrf_hz
    base = res[res["sweep"].isin(["m_dv", "zeta_rp"]) & res["value"].isin([593.3, 151.5])]
    np.testing.assert_allclose(base["jaxvib_hz"], lowest, rtol=1e-4)  # value printed to 1e-4
    metrics = pd.read_csv(tmp_path / "metrics.csv")
    assert len(metrics) == 8 and metrics["mean_rel_err"].between(0, 10).all()
    png = tmp_path / "fig4.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size < 300_000
    report = (tmp_path / "REPORT.md").read_text()
    assert "Best mean relative error per sweep" in report and "`lowest`" in report
