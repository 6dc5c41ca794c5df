"""Table III as data (experiments/table3/data) and the ``jaxvib table3`` re-run."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from records import assert_recorded
from typer.testing import CliRunner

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
        ("suspension", 2.4e5, "K_t"),  # swapped against the appendix (docs/model.md)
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
        expected = model.input_targets(name, nominal)
        assert set(targets) == set(expected)
        for t, offset in targets.items():
            assert offset == pytest.approx(expected[t], abs=1e-12)
    assert sweeps["suspension"].readings["labelled"].input == "K_S"
    assert sweeps["suspension"].readings["baseline"].input == "K_t"


def test_cli_table3_json_is_the_summary_and_the_metrics(tmp_path, model, sweeps, monkeypatch):
    """``--json``: one JSON object on stdout holding the run's numbers (the search and the
    report writer replaced by stand-ins: this checks what the command prints)."""
    import jaxvib.analysis.table3_search as search_module
    import jaxvib.report.table3 as report_module
    from jaxvib.analysis.table3_search import Table3Run

    summary = pd.DataFrame(
        [
            {"sweep": name, "best_rule": "mode:15", "best_reading": "baseline",
             "best_formulation": "paper", "best_mean_rel_err": 0.1 + i / 100,
             "best_pearson": 0.9, "best_mode": "mode:15", "best_mode_reading": "baseline",
             "best_mode_formulation": "paper", "best_mode_mean_rel_err": 0.2 + i / 100,
             "nearest_floor": 0.05, "default_mean_rel_err": float("nan") if i else 0.3}
            for i, name in enumerate(sweeps)
        ]
    )  # fmt: skip
    metrics = pd.DataFrame(
        {"sweep": list(sweeps), "mean_rel_err": np.linspace(0.1, 0.2, len(sweeps))}
    )
    run = Table3Run(None, metrics, None, {}, summary, ("lowest",), "lowest", "paper")
    written = [tmp_path / "out" / "summary.csv"]
    monkeypatch.setattr(search_module, "run_table3_search", lambda *a, **k: run)
    monkeypatch.setattr(report_module, "write_table3_report", lambda *a, **k: written)
    result = CliRunner().invoke(
        app, ["table3", "--out", str(tmp_path / "out"), "-f", "paper", "--json"]
    )
    assert result.exit_code == 0, result.output
    obj = json.loads(result.stdout)  # stdout is the object alone; the header went to stderr
    assert "Table III:" in result.stderr
    assert obj["model"] == model.name and obj["formulations"] == ["paper"]
    assert obj["sweeps"] == list(sweeps) and obj["files"] == [str(written[0])]
    assert obj["rules"] == ["lowest"] and obj["default_rule"] == "lowest"
    assert pd.DataFrame(obj["summary"]).fillna(np.nan).equals(summary)  # NaN is null in JSON
    assert obj["summary"][1]["default_mean_rel_err"] is None
    assert [r["mean_rel_err"] for r in obj["metrics"]] == metrics["mean_rel_err"].tolist()


@pytest.mark.slow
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
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    obj = json.loads(result.stdout)
    tmp_path = tmp_path / "out"
    res = pd.read_csv(tmp_path / "results.csv")
    assert list(res.columns[:6]) == REQUIRED
    points = 8 * 2 + 8 * 2 + 7 * 4  # two readings for each stiffness sweep
    rules = {model.default_preset, "lowest"}  # the default preset always runs, first
    assert len(res) == 2 * points
    assert set(res["rule"]) == rules and set(res["formulation"]) == {"paper"}
    res = res[res["rule"] == "lowest"]
    np.testing.assert_allclose(res["rel_err"], res["jaxvib_hz"] / res["paper_hz"] - 1, rtol=1e-5)
    # every baseline row but the (re-labelled) stiffness ones is the appendix design
    lowest = analyse(model, nominal, formulation="paper", rule="lowest").mlrf_hz
    base = res[res["sweep"].isin(["m_dv", "zeta_rp"]) & res["value"].isin([593.3, 151.5])]
    np.testing.assert_allclose(base["jaxvib_hz"], lowest, rtol=1e-4)  # value printed to 1e-4
    metrics = pd.read_csv(tmp_path / "metrics.csv")
    assert len(metrics) == 16 and metrics["mean_rel_err"].between(0, 10).all()
    png = tmp_path / "fig4.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size < 300_000
    report = (tmp_path / "REPORT.md").read_text()
    assert "## The whole search" in report and "`lowest`" in report
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert list(summary["sweep"]) == list(load_table3(DATA))
    printed = pd.DataFrame(obj["summary"])  # --json prints the numbers summary.csv holds
    numbers = summary.select_dtypes("number").columns
    np.testing.assert_allclose(printed[numbers], summary[numbers], rtol=1e-5)
    written = [str("out" / p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file()]
    assert sorted(obj["files"]) == sorted(written)  # as given: --out out
    assert (summary["best_mean_rel_err"] <= summary["default_mean_rel_err"]).all()
    assert (summary["nearest_floor"] <= summary["best_mean_rel_err"]).all()
    assert "the default rule" in assert_recorded(tmp_path, "table3").headline


# The best mean relative error per sweep that the seven hand-picked rules reached before the
# whole search existed (experiments/table3/REPORT.md of commit f706e33).
BEST_HAND_PICKED = {
    "suspension": 0.309,
    "tyres": 0.259,
    "zeta_fp": 0.334,
    "zeta_rp": 0.352,
    "m_dv": 0.296,
    "m_rp": 0.163,
}


@pytest.fixture(scope="module")
def search(model, nominal, sweeps):
    from jaxvib.analysis.table3_search import search_table3

    return search_table3(model, nominal, sweeps, formulations=model.formulations)


@pytest.mark.slow
def test_search_finds_a_fixed_mode_better_than_the_hand_picked_best(search, sweeps):
    frame, _ = search
    for name, previous in BEST_HAND_PICKED.items():
        modes = frame[(frame["sweep"] == name) & (frame["family"] == "mode")]
        best = modes["mean_rel_err"].min()
        assert best < previous, (name, best, previous)
        # the floor (nearest mode at every point) bounds every reading from below
        assert (
            frame[frame["sweep"] == name]["mean_rel_err"].dropna()
            >= modes["nearest_mean_rel_err"].min() - 1e-12
        ).all()


def test_search_candidates_come_from_the_model(model):
    from jaxvib.analysis.table3_search import SHARE_THRESHOLDS, candidate_rules
    from jaxvib.core.mlrf import parse_rule

    rules = candidate_rules(model)
    names = [r[0] for r in rules]
    assert names[: model.n_dof] == [f"mode:{n}" for n in range(1, model.n_dof + 1)]
    n_targets = len(model.groups) + len(model.bodies) + len(model.dof_names)
    assert len(names) == model.n_dof + n_targets * len(SHARE_THRESHOLDS) == len(set(names))
    for text in names:  # every candidate is a rule a user can write
        parse_rule(text, model)


@pytest.mark.slow
def test_search_selection_equals_the_evaluator(model, nominal, sweeps, search):
    """The numpy selection of the search picks what jaxvib.core.selection.select_mode picks."""
    from jaxvib.analysis.table3 import run_table3

    _, curves = search
    rules = ["mode:16", "share:front_tyres>=0.5", "share:ph_Tg>=0.3", "share:Tg>=0.7"]
    res = run_table3(model, nominal, sweeps, formulations=[model.formulation], rules=rules)
    for (sweep, reading, rule), g in res.groupby(["sweep", "reading", "rule"]):
        got = curves[(sweep, reading, model.formulation, rule)]
        np.testing.assert_allclose(got, g["jaxvib_hz"].to_numpy(), rtol=1e-9, equal_nan=True)
