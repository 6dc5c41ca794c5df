"""``jaxvib optimise`` through a local typer app (the integrator lists the module)."""

from __future__ import annotations

import json

import pandas as pd
import pytest
import typer
from records import assert_recorded
from typer.testing import CliRunner

from jaxvib.cli.common import UsageError
from jaxvib.cli.optimise import parse_bounds, register
from jaxvib.report.robust import ABNORMAL, optimiser_message


def _app():
    app = typer.Typer()
    register(app)

    @app.callback()
    def _root():  # keeps "optimise" a sub-command
        pass

    return app


def test_bad_input_is_one_clear_line():
    runner = CliRunner()
    r = runner.invoke(_app(), ["optimise"])
    assert r.exit_code == 2 and "--design" in r.output
    r = runner.invoke(_app(), ["optimise", "-d", "m_dv", "--statistic", "median"])
    assert r.exit_code == 2 and "'median'" in r.output
    r = runner.invoke(_app(), ["optimise", "-d", "m_dv", "--statistic", "prob-below"])
    assert r.exit_code == 2 and "--below" in r.output
    with pytest.raises(UsageError, match="m_dv=9:1"):
        parse_bounds(["m_dv=9:1"])
    with pytest.raises(UsageError, match="NAME=LOW:HIGH"):
        parse_bounds(["m_dv=9"])


def test_an_abnormal_stop_says_why():
    """scipy's L-BFGS-B ends a failed line search with "ABNORMAL: " and nothing after it."""
    import numpy as np
    from scipy import optimize

    def wrong_slope(x):  # the gradient's sign flipped: no step along it lowers f
        return float(np.sum(x**2)), -2 * x

    res = optimize.minimize(
        wrong_slope, np.array([1.0, 2.0]), jac=True, method="L-BFGS-B", bounds=[(-5, 5)] * 2
    )
    assert not res.success and res.message.split(":")[1].strip() == ""
    assert optimiser_message(res.message) == ABNORMAL and "line search" in ABNORMAL
    ok = "CONVERGENCE: RELATIVE REDUCTION OF F <= FACTR*EPSMCH"
    assert optimiser_message(ok) == ok


@pytest.mark.slow
def test_optimise_default_study_json(tmp_path):
    args = ["optimise", "-d", "m_dv", "-d", "zeta_rp", "--statistic", "mean", "--n", "64",
            "--n-verify", "64", "--max-iter", "3", "--out", str(tmp_path), "--json"]  # fmt: skip
    r = CliRunner().invoke(_app(), args)
    assert r.exit_code == 0, r.output
    obj = json.loads(r.output[r.output.index("{") :])
    assert [d["variable"] for d in obj["design"]] == ["m_dv", "zeta_rp"]
    assert obj["verification"]["n"] == 64
    lo, hi = obj["verification"]["ci"]
    assert lo <= obj["verification"]["improvement"] <= hi
    hist = pd.read_parquet(tmp_path / "history.parquet")
    assert len(hist) == len(obj["history"]) and {"m_dv", "zeta_rp"} <= set(hist.columns)
    assert (tmp_path / "history.png").stat().st_size > 0
    record = assert_recorded(tmp_path, "optimise")
    assert "fresh sample of 64" in record.headline
