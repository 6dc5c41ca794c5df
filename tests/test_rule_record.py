"""Runs record their MLRF rule (name and text) and warn when the selected mode is rarely a
frame mode (< 1 % frame energy in > 1 % of the ok samples)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from jaxvib.cli import app
from jaxvib.estimators.summary import LOW_FRAME_SHARE, low_frame_fraction, mlrf_summary


def test_low_frame_fraction_counts_ok_rows_only():
    share = np.array([0.0, 0.5, 0.005, 0.2, 0.0])
    ok = np.array([True, True, True, True, False])
    assert low_frame_fraction(share, ok) == pytest.approx(2 / 4)
    assert low_frame_fraction(share, np.zeros(5, bool)) == 0.0


def test_summary_warns_past_one_percent_and_names_the_rule():
    n = 1000
    status = np.array(["ok"] * n, dtype=object)
    share = np.full(n, 0.3)
    share[:10] = LOW_FRAME_SHARE / 2  # exactly 1 %: not more than 1 %, no warning
    quiet = mlrf_summary(np.full(n, 1.0), status, frame_share=share, rule="r = share:x>=0.3")
    assert quiet.warnings == () and quiet.rule == "r = share:x>=0.3"
    assert quiet.to_dict()["warnings"] == [] and quiet.low_frame_fraction == 0.01
    share[10] = 0.0  # 1.1 %
    loud = mlrf_summary(np.full(n, 1.0), status, frame_share=share, rule="r = share:x>=0.3")
    assert len(loud.warnings) == 1 and "r = share:x>=0.3" in loud.warnings[0]


@pytest.mark.slow
def test_run_prints_rule_and_warns_for_the_wheel_hop_preset(tmp_path):
    from jaxvib.models import HOWITZER

    text = HOWITZER.default_study_text()
    assert 'rule = "longitudinal"' in text  # the default study's rule, argued in the README
    study = tmp_path / "wheel.toml"
    study.write_text(text.replace('rule = "longitudinal"', 'rule = "paper-number"'))
    res = CliRunner().invoke(
        app, ["run", str(study), "-n", "256", "--out", str(tmp_path / "r"), "--no-progress"]
    )
    assert res.exit_code == 0, res.output
    assert "MLRF rule paper-number = share:rear_tyres>=0.5" in res.output
    assert "warning: in " in res.output and "frame bodies" in res.output
    res = CliRunner().invoke(
        app, ["run", "-n", "256", "--out", str(tmp_path / "d"), "--no-progress"]
    )
    assert res.exit_code == 0, res.output
    assert "MLRF rule longitudinal = compliance:ph_Tg" in res.output
    assert "frame bodies" not in res.output


@pytest.mark.slow
def test_sweep_records_the_rule_and_warns_for_the_wheel_hop_preset():
    from jaxvib.analysis.sweep import run_sweep
    from jaxvib.models import HOWITZER

    base = HOWITZER.reference_parameters().values
    kw = {"formulation": HOWITZER.formulation, "n_frequencies": 2}
    hop = run_sweep(HOWITZER, base, "K_S", [1e5, 3e5], rule="paper-number", **kw)
    assert hop.rule_name == "paper-number" and hop.rule == "share:rear_tyres>=0.5"
    assert "paper-number = share:rear_tyres>=0.5" in hop.low_frame_warning
    pitch = run_sweep(HOWITZER, base, "K_S", [1e5, 3e5], rule=HOWITZER.default_preset, **kw)
    assert pitch.low_frame_warning is None
