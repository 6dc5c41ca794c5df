"""``jaxvib update`` through a local typer app (the integrator lists the module)."""

from __future__ import annotations

import json

import pandas as pd
import pytest
import typer
from records import assert_recorded
from typer.testing import CliRunner

from jaxvib.cli.common import UsageError
from jaxvib.cli.update import parse_targets, register


def _app():
    app = typer.Typer()
    register(app)

    @app.callback()
    def _root():
        pass

    return app


def test_targets_and_bad_input():
    assert parse_targets(["share:rear_tyres>=0.5=10.86", "mode:3=1"]) == [
        ("share:rear_tyres>=0.5", 10.86),
        ("mode:3", 1.0),
    ]
    with pytest.raises(UsageError, match="RULE=HZ"):
        parse_targets(["mode:3"])
    with pytest.raises(UsageError, match="> 0 Hz"):
        parse_targets(["mode:3=-2"])
    runner = CliRunner()
    r = runner.invoke(_app(), ["update", "--fit", "K_t"])
    assert r.exit_code == 2 and "--target" in r.output
    r = runner.invoke(_app(), ["update", "-t", "mode:3=1"])
    assert r.exit_code == 2 and "--fit" in r.output
    r = runner.invoke(_app(), ["update", "-t", "mode:3=1", "--fit", "K_t", "-f", "nope"])
    assert r.exit_code == 2 and "'nope'" in r.output


@pytest.mark.slow
def test_update_json_recovers_a_generated_frequency(tmp_path):
    """One parameter, one target made by the model at K_t x 1.2: the fit gives 1.2."""
    from jaxvib.evaluate import analyse
    from jaxvib.models import HOWITZER

    nom = dict(HOWITZER.reference_parameters().values)
    f = analyse(HOWITZER, {**nom, "K_t": 1.2 * nom["K_t"]}, formulation=HOWITZER.formulation,
                rule="mode:18").mlrf_hz  # fmt: skip
    args = ["update", "-t", f"mode:18={f!r}", "--fit", "K_t", "-o", str(tmp_path), "--json"]
    r = CliRunner().invoke(_app(), args)
    assert r.exit_code == 0, r.output
    obj = json.loads(r.output[r.output.index("{") :])
    (row,) = obj["parameters"]
    assert row["ratio"] == pytest.approx(1.2, rel=1e-8)
    assert obj["s2_source"] == "assumed sigma"
    assert pd.read_parquet(tmp_path / "update.parquet")["parameter"].tolist() == ["K_t"]
    assert (tmp_path / "update.png").stat().st_size > 0
    assert "K_t x1.2" in assert_recorded(tmp_path, "update").headline


@pytest.mark.slow
def test_each_scans_an_input_named_after_its_parameter_once(tmp_path):
    """zeta_fp is a parameter and the input that moves the front depot with its mounts: --each
    scans it once, as the input, and the scan moves it (listed twice, it never moved)."""
    args = ["update", "-t", "longitudinal=10.86", "--each", "-o", str(tmp_path), "--json"]
    r = CliRunner().invoke(_app(), args)
    assert r.exit_code == 0, r.output
    obj = json.loads(r.output[r.output.index("{") :])
    rows = [row for row in obj["single_changes"] if row["parameter"] in ("zeta_fp", "zeta_rp")]
    assert sorted(row["parameter"] for row in rows) == ["zeta_fp", "zeta_rp"]
    assert all(row["ratio"] < 0.9 for row in rows)  # both fall (negative elasticities)
