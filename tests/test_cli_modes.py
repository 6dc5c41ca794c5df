"""`jaxvib modes` and `jaxvib params` through typer's test runner."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from jaxvib.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def modes_json():
    result = runner.invoke(app, ["modes", "--json", "-f", "both"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


@pytest.mark.slow
def test_modes_json_both_formulations(modes_json, model):
    out = modes_json
    preset = model.presets[model.default_preset]
    assert out["formulation"] == model.formulations[0] and out["rule"] == preset.rule
    assert out["rule_name"] == model.default_preset
    assert len(out["frequencies_hz"]) == 23 and len(out["labels"]) == 23
    assert np.all(np.diff(out["frequencies_hz"]) >= 0)
    assert out["mlrf_hz"] == out["frequencies_hz"][out["mlrf_mode"] - 1]
    assert set(out["by_formulation"]) == {"paper", "absolute"}
    assert out["by_formulation"]["absolute"]["frequencies_hz"][0] == pytest.approx(0.2555, abs=1e-3)


@pytest.mark.slow
def test_paper_number_preset_matches_the_papers_number():
    result = runner.invoke(app, ["modes", "--json", "-f", "paper", "--rule", "paper-number"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["rule"] == "share:rear_tyres>=0.5" and out["rule_name"] == "paper-number"
    assert out["mlrf_hz"] == pytest.approx(10.908, abs=1e-3) and "tyre" in out["mlrf_label"]


@pytest.mark.slow
def test_modes_table_with_override_and_rule():
    result = runner.invoke(
        app, ["modes", "-f", "paper", "-s", "K_o=620", "-s", "K_f=620", "--rule", "lowest"]
    )
    assert result.exit_code == 0, result.output
    assert "23 modes" in result.output and "<- MLRF" in result.output
    assert "rule lowest" in result.output
    # doubling both tank springs raises the lowest (tank hop) mode by about sqrt(2)
    line = [ln for ln in result.output.splitlines() if ln.startswith("MLRF")][0]
    assert float(line.split()[2]) == pytest.approx(0.2555 * 2**0.5, rel=0.05)


@pytest.mark.parametrize(
    "args, message",
    [
        (["modes", "--set", "m_t=-1"], "[m_t] m_t is a mass and must be > 0"),
        (["modes", "--set", "K_SFF=3"], "unknown parameter 'K_SFF'"),
        (["modes", "--rule", "share:Tgg>=0.5"], "unknown target 'Tgg'"),
        (["modes", "--formulation", "relative"], "formulation must be one of"),
        (["modes", "--params", "missing.toml"], "missing.toml: parameter file not found"),
    ],
)
def test_modes_bad_input_is_one_clear_line(args, message):
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert message in result.output


def test_params_lists_values_units_sources():
    result = runner.invoke(app, ["params", "--json", "--set", "K_SF=6e4"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["K_SF"] == {
        "value": 6e4, "unit": "N/m", "kind": "stiffness",
        "source": "appendix K_SF (K_SFR = K_SFL, paper II.C)", "overridden": True,
    }  # fmt: skip
    table = runner.invoke(app, ["params"])
    assert "zeta_dv" in table.output and "assumption (docs/model.md)" in table.output


def test_help_is_useful():
    for cmd in (["--help"], ["modes", "--help"], ["params", "--help"]):
        result = runner.invoke(app, cmd)
        assert result.exit_code == 0
    assert "share:TARGETS>=X" in runner.invoke(app, ["modes", "--help"]).output
