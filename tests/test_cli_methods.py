"""``jaxvib shapley``, ``jaxvib morris`` and ``jaxvib sensitivity --second-order
--target-halfwidth`` through typer's CliRunner: bad input refused before any solve, and small
real runs of the model (slow: they compile it)."""

from __future__ import annotations

import json

import pytest
from records import assert_recorded
from studies import cli_study
from typer.testing import CliRunner

from jaxvib.cli import app

STUDY = cli_study(n_samples=64, chunk_size=256)
CORRELATION = '[correlation]\n"K_t,m_t" = 0.5\n'


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("studies")
    plain, corr = root / "plain.toml", root / "corr.toml"
    plain.write_text(STUDY)
    corr.write_text(STUDY + CORRELATION)
    return plain, corr


@pytest.mark.parametrize(
    "args,match",
    [
        (["shapley", "{corr}", "--inner", "1"], "--inner must be >= 2"),
        (["shapley", "{corr}", "--confidence", "1.5"], "--confidence must be in (0, 1)"),
        (["morris", "{plain}", "--levels", "5"], "--levels must be an even number"),
        (["morris", "{plain}", "--trajectories", "1"], "--trajectories must be >= 2"),
        (["morris", "{corr}", "--trajectories", "4"], "independent inputs"),
        (["morris", "{plain}", "--mapping", "centered"], "--mapping must be one of grid"),
        (["shapley", "{corr}", "--target-halfwidth", "0"], "--target-halfwidth must be > 0"),
        (["shapley", "{corr}", "--max-permutations", "10"], "--max-permutations must be >="),
        (["sensitivity", "{corr}", "--n", "8"], "jaxvib shapley"),
    ],
)
def test_bad_input_is_refused_before_any_solve(runner, files, tmp_path, args, match):
    plain, corr = files
    args = [a.format(plain=plain, corr=corr) for a in args]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and match in result.output, result.output
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_shapley_on_a_correlated_study(runner, files, tmp_path):
    _, corr = files
    args = ["shapley", str(corr), "--permutations", "100", "--n-var", "200"]
    result = runner.invoke(app, [*args, "--out", str(tmp_path), "--json"])
    assert result.exit_code == 0, result.output
    obj = json.loads(result.stdout)
    values = [p["shapley"]["value"] for p in obj["parameters"].values()]
    assert sum(values) == pytest.approx(1.0, abs=1e-12)
    assert obj["correlated"] == "true" and obj["n_evaluations"] == str(200 + 100 * 1 * 3)
    assert (tmp_path / "shapley.parquet").exists() and (tmp_path / "shapley.png").exists()
    assert "Shapley effect = " in assert_recorded(tmp_path, "shapley").headline


@pytest.mark.slow
def test_morris_and_second_order_convergence(runner, files, tmp_path):
    plain, _ = files
    result = runner.invoke(
        app, ["morris", str(plain), "--trajectories", "20", "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    assert "Morris screening: " in result.stdout and "Spearman" in result.stdout
    assert "mu* = " in assert_recorded(tmp_path, "morris").headline
    args = ["sensitivity", str(plain), "--n", "32", "--max-n", "64", "--bootstrap", "50"]
    result = runner.invoke(
        app,
        [*args, "--second-order", "--target-halfwidth", "1e-6", "--out", str(tmp_path), "--json"],
    )
    assert result.exit_code == 0, result.output
    obj = json.loads(result.stdout)
    assert obj["n_evaluations"] == 64 * (2 * 2 + 2) and not obj["converged"]
    assert obj["second_order"][0]["parameters"] == ["K_t", "m_t"]
    assert sorted({r["n"] for r in obj["convergence"]}) == [32, 64]
    for key in ("second_order", "convergence", "convergence_png"):
        assert obj["files"][key].startswith(str(tmp_path))
