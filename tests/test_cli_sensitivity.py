"""``jaxvib sensitivity`` and ``jaxvib gradient`` through typer's CliRunner on small cases."""

from __future__ import annotations

import json
import re

import numpy as np
import pyarrow.parquet as pq
import pytest
from records import assert_recorded
from studies import cli_study
from typer.testing import CliRunner

from jaxvib.cli import app

STUDY = cli_study(n_samples=256, chunk_size=512)


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


@pytest.fixture(scope="module")
def study_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("study") / "small.toml"
    path.write_text(STUDY)
    return path


@pytest.fixture(scope="module")
def sensitivity_json(runner, study_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("sens")
    args = ["sensitivity", str(study_file), "--n", "256", "--bootstrap", "200"]
    result = runner.invoke(app, [*args, "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    record = assert_recorded(out, "sensitivity")
    assert [t.file for t in record.tables] == ["sobol.parquet"] and "ST = " in record.headline
    return json.loads(result.stdout), out


@pytest.mark.slow
def test_sensitivity_json(sensitivity_json):
    obj, out = sensitivity_json
    assert list(obj["parameters"]) == ["K_t", "m_t"]
    assert obj["n"] == 256 and obj["n_evaluations"] == 256 * 4 and obj["n_failed"] == 0
    for name, p in obj["parameters"].items():
        for key in ("S1", "ST"):
            lo, hi = p[key]["ci"]
            assert lo <= p[key]["value"] <= hi, (name, key)
        # Sobol-Kucherenko: ST <= bound (a theorem); allow the estimate's own interval
        assert p["dgsm_bound"] >= p["ST"]["ci"][0]
    # the MLRF here is a tyre mode, f ~ sqrt(K / m): K_t and m_t act almost additively and
    # almost linearly over these ranges, so the three measures agree to the CI width
    k = obj["parameters"]["K_t"]
    assert k["S1"]["value"] == pytest.approx(k["linear_share"], abs=0.15)
    assert sum(p["S1"]["value"] for p in obj["parameters"].values()) == pytest.approx(1, abs=0.1)
    # Parquet file with the same numbers and provenance
    table = pq.read_table(out / "sobol.parquet")
    meta = {k.decode(): v.decode() for k, v in table.schema.metadata.items()}
    assert meta["n"] == "256" and meta["seed"] == "7" and meta["study_hash"] == obj["study_hash"]
    # the rule's name and text, the flagged-sample counts and the gradient rule are recorded
    assert obj["rule_name"] == meta["rule_name"] == "paper-number"
    assert obj["rule"] == meta["rule"] and obj["rule"] != "paper-number"
    assert obj["n_flagged_cluster"] + obj["n_not_ok_a_rows"] + obj["n_gradient_rows"] == 256
    assert meta["gradient_rule"] == obj["gradient_rule"] and "mlrf_cluster" in obj["gradient_rule"]
    frame = table.to_pandas().set_index("parameter")
    np.testing.assert_allclose(frame.loc["K_t", "S1"], k["S1"]["value"], rtol=1e-15)
    np.testing.assert_allclose(
        frame.loc["m_t", "dgsm_bound"], obj["parameters"]["m_t"]["dgsm_bound"]
    )


@pytest.mark.slow
def test_sensitivity_table_with_target(runner, study_file, tmp_path):
    args = ["sensitivity", str(study_file), "--n", "128", "--bootstrap", "100"]
    result = runner.invoke(
        app, [*args, "--target-halfwidth", "1e-6", "--max-n", "256", "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    text = result.stdout
    assert "N = 256 base rows" in text and "NOT reached" in text
    assert "K_t" in text and "DGSM bound" in text
    assert "flagged at a repeated eigenvalue" in text and "MLRF = rule paper-number" in text
    assert (tmp_path / "sobol.parquet").exists()


def test_sensitivity_bad_input(runner, study_file, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(STUDY.replace("low = 1.5e5", "low = 5.5e5"))
    result = runner.invoke(app, ["sensitivity", str(bad), "--n", "64"])
    assert result.exit_code == 2 and "error:" in result.output and "K_t" in result.output
    result = runner.invoke(app, ["sensitivity", str(study_file), "--n", "1"])
    assert result.exit_code == 2 and "--n" in result.output


@pytest.mark.slow
def test_gradient_command(runner, tmp_path):
    png = tmp_path / "tornado.png"
    args = ["gradient", "--set", "K_t=3e5", "--top", "5", "--fd", "--tornado", str(png)]
    args += ["--rule", "paper-number"]  # the rear wheel hop: f = sqrt((K_t + K_S) / m_t) / 2 pi
    result = runner.invoke(app, [*args, "--json"])
    assert result.exit_code == 0, result.output
    obj = json.loads(result.stdout)
    rows = obj["parameters"]
    assert len(rows) == 5 and rows[0]["name"] == "m_t"
    assert rows[0]["elasticity"] == pytest.approx(-0.5, abs=1e-6)
    assert obj["mlrf_hz"] > 11.0  # a stiffer tyre than the appendix's 2.4e5 N/m
    for row in rows:
        assert not row["fd_mode_switched"]
        if abs(row["elasticity"]) > 1e-6:  # resolvable by FD: relative check
            assert row["fd_rel_error"] < 1e-5, row
        else:  # the mode does not feel it (|e| ~ 1e-29): FD must see nothing either
            assert abs(row["fd_elasticity"] - row["elasticity"]) < 1e-8, row
    assert sum(abs(r["elasticity"]) > 1e-6 for r in rows) >= 4  # m_t, K_t, K_SM, K_SB
    assert png.read_bytes()[:4] == b"\x89PNG"
    result = runner.invoke(app, ["gradient", "--formulation", "bogus"])
    assert result.exit_code == 2 and "error:" in result.output


def test_sensitivity_refuses_a_design_that_does_not_fit(runner, study_file, tmp_path):
    """The memory a design needs is estimated before anything is allocated."""
    from jaxvib.estimators.sobol_memory import check_memory, memory_estimate

    result = runner.invoke(app, ["sensitivity", str(study_file), "--n", "100000000000"])
    assert result.exit_code == 2, result.output
    assert "GiB" in result.output and "100000000000" in result.output
    assert not (tmp_path / "sensitivity").exists()
    # the estimate grows linearly in N and the check refuses exactly above the fraction
    assert memory_estimate(2048, 6, 6) - memory_estimate(1024, 6, 6) == (
        memory_estimate(3072, 6, 6) - memory_estimate(2048, 6, 6)
    )
    need = memory_estimate(4096, 6, 6)
    assert check_memory(4096, 6, 6, available=2 * need) == need
    with pytest.raises(ValueError, match="GiB"):
        check_memory(4096, 6, 6, available=2 * need - 2)


def test_command_summaries_are_whole_sentences():
    """--help lists each command by the first paragraph of its docstring: one short sentence."""
    import typer.main

    commands = typer.main.get_command(app).commands
    assert len(commands) >= 12
    for name, command in commands.items():
        first = command.help.strip().split("\n\n")[0]
        assert "\n" not in first and len(first) <= 88 and first.endswith("."), (name, first)


@pytest.mark.slow
def test_gradient_at_a_repeated_eigenvalue_flags_it(runner):
    """K_SF = K_SM = K_SB makes the rear hop cluster three-fold: no plain gradient is printed."""
    args = ["gradient", "--set", "K_SF=210000", "--rule", "paper-number", "--top", "5"]
    text = runner.invoke(app, args)
    assert text.exit_code == 0, text.output
    assert "FLAG: the selected eigenvalue is repeated" in text.stdout and "d mean/dp" in text.stdout
    # a derivative at the round-off of its parameter's is printed as 0, not as 1e-22 (the
    # first two lines give the modes' relative gap, which is round-off-sized here)
    derivatives = "\n".join(text.stdout.splitlines()[2:])
    assert not re.search(r"e-(1[3-9]|[2-9]\d)", derivatives), text.stdout
    result = runner.invoke(app, [*args, "--json"])
    obj = json.loads(result.stdout)
    assert obj["gradient_defined"] is False and obj["cluster"]["size"] == 3
    c = obj["cluster"]
    assert len(c["modes"]) == 3 and obj["mlrf_mode"] in c["modes"]
    assert 0.0 in c["directional_derivatives"]["K_SF"] and c["right"]["K_SF"] == 0.0
    for row in obj["parameters"]:  # the rows hold the cluster mean's gradient, and say so
        assert row["gradient"] == pytest.approx(c["mean_gradient"][row["name"]], rel=1e-12)
        slopes = c["directional_derivatives"][row["name"]]
        # the mean of the branch slopes is the slope of the mean
        assert np.mean(slopes) == pytest.approx(row["gradient"], rel=1e-9, abs=1e-18)
    away = runner.invoke(app, ["gradient", "--rule", "paper-number", "--top", "3", "--json"])
    assert json.loads(away.stdout)["gradient_defined"] is True
