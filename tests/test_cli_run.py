"""`jaxvib run`, `jaxvib summary` and `jaxvib report` through typer's test runner; summary
statistics."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import typer
from scipy.stats import norm
from synthetic_run import write_fake_run
from typer.testing import CliRunner

from jaxvib.cli.run import register
from jaxvib.driver.run import RunResult
from jaxvib.estimators.summary import mlrf_summary, wilson_interval
from jaxvib.models import DEFAULT_MODEL, MODELS
from jaxvib.study import default_study

app = typer.Typer()  # only this module's commands: others' modules may be mid-change
register(app)

runner = CliRunner()

SMALL_STUDY = """
[study]
design = "lhs"
n_samples = 2000
seed = 11
chunk_size = 1024
output_dir = "runs/small"
[outputs]
n_frequencies = 6
gradients = true
[vary.K_t]
distribution = "uniform"
low = 5.0e4
high = 5.0e5
[vary.m_dv]
distribution = "triangular"
low = 500.0
mode = 900.0
high = 1500.0
"""


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("cli")
    study = base / "small.toml"
    study.write_text(SMALL_STUDY)
    out = base / "out"
    result = runner.invoke(app, ["run", str(study), "--out", str(out), "--below", "12"])
    return study, out, result


def test_run_prints_summary(small_run):
    _, out, result = small_run
    assert result.exit_code == 0, result.output
    assert "N = 2000" in result.stdout and "excluded = 0" in result.stdout
    assert "P(MLRF < 12 Hz)" in result.stdout
    df = pd.read_parquet(out)
    assert len(df) == 2000 and {"grad_K_t", "grad_m_dv", "f6_hz"} <= set(df.columns)
    mean = df["mlrf_hz"].mean()
    assert f"MLRF mean = {mean:.4f} Hz" in result.stdout


def test_summary_json_matches_the_rows(small_run):
    _, out, _ = small_run
    hist = out.parent / "hist.png"
    values = pd.read_parquet(out, columns=["mlrf_hz"])["mlrf_hz"].to_numpy()
    below = float(np.median(values))  # a threshold with samples on both sides
    result = runner.invoke(
        app, ["summary", str(out), "--json", "--below", repr(below), "--hist", str(hist)]
    )
    assert result.exit_code == 0, result.output
    s = json.loads(result.stdout)
    assert s["n"] == 2000 and s["failed"] == 0 and s["complete"] is True
    assert s["mlrf_mean_hz"] == pytest.approx(values.mean(), rel=1e-12)
    assert s["mlrf_sd_hz"] == pytest.approx(values.std(ddof=1), rel=1e-12)
    for q in ("0.01", "0.05", "0.5", "0.95", "0.99"):
        assert s["mlrf_quantiles_hz"][q] == pytest.approx(np.quantile(values, float(q)), rel=1e-12)
    k = int((values < below).sum())
    assert s["below"]["count"] == k and s["below"]["p"] == pytest.approx(k / 2000)
    lo, hi = s["below"]["ci"]
    assert lo < k / 2000 < hi
    assert hist.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_run_again_resumes_nothing(small_run):
    study, out, _ = small_run
    result = runner.invoke(app, ["run", str(study), "--out", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "computed 0 chunk(s), kept 2" in result.stderr
    assert "N = 2000" in result.stdout


def test_run_json_is_the_summary_and_the_run_record(small_run):
    study, out, _ = small_run
    result = runner.invoke(app, ["run", str(study), "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    obj = json.loads(result.stdout)  # strict JSON: one object, nothing else on stdout
    assert obj["n"] == 2000 and obj["complete"] is True
    assert obj["run"]["computed"] == 0 and obj["run"]["skipped"] == 2


def test_run_refuses_a_changed_study(small_run):
    study, out, _ = small_run
    result = runner.invoke(app, ["run", str(study), "--out", str(out), "--chunk-size", "512"])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert lines[-1].startswith("error: ") and "holds this study" in lines[-1]
    assert str(out) in lines[-1] and "chunk_size 1024" in lines[-1]


def test_run_refuses_to_grow_an_lhs_study_with_the_reason(small_run):
    study, out, _ = small_run
    listing = sorted(p.name for p in out.rglob("*"))
    result = runner.invoke(app, ["run", str(study), "--out", str(out), "--n-samples", "3000"])
    assert result.exit_code == 2
    assert "cannot grow this lhs study from 2000 to 3000" in result.stderr
    assert sorted(p.name for p in out.rglob("*")) == listing


def test_run_refuses_a_model_the_study_file_does_not_name(small_run, tmp_path):
    study, done, _ = small_run  # names no model: a study of the default model
    other = next(name for name in MODELS if name != DEFAULT_MODEL)
    out = tmp_path / "never"
    result = runner.invoke(app, ["run", str(study), "--model", other, "--out", str(out)])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: --model {other}: {study}")
    assert f"is a study of model {DEFAULT_MODEL!r}" in lines[0]
    assert not out.exists()
    # the model the file names is no conflict (the finished run: nothing is computed again)
    same = runner.invoke(app, ["run", str(study), "--model", DEFAULT_MODEL, "--out", str(done)])
    assert same.exit_code == 0, same.output


@pytest.mark.parametrize("name", list(MODELS))
def test_run_model_without_a_study_runs_that_models_builtin_study(name, tmp_path, monkeypatch):
    import jaxvib.driver

    ran = []

    def fake_run_study(study, out_dir, **kwargs):  # the rows, without the solves
        ran.append(study)
        write_fake_run(study, out_dir)
        return RunResult(
            out_dir=out_dir, n_chunks=1, computed=1, skipped=0, rows=64, failed=0, problems=(),
            removed=(), notes=(), complete=True, seconds=1.0, cpu_seconds=1.0,
            executor="fake", compilations=0,
        )  # fmt: skip

    monkeypatch.setattr(jaxvib.driver, "run_study", fake_run_study)
    out = tmp_path / name
    args = ["run", "--model", name, "--out", str(out), "-n", "64", "-c", "64", "--json"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    expected = default_study(name).replace(n_samples=64, chunk_size=64, output_dir=str(out))
    assert ran == [expected] and ran[0].model == name
    assert json.loads(result.stdout)["n"] == 64


def test_report_json_holds_the_summary_the_page_shows(tmp_path):
    run_dir = write_fake_run(
        default_study().replace(n_samples=300, chunk_size=100), tmp_path / "run"
    )
    from jaxvib.report.record import Column, Table, write_record

    beside = tmp_path / "run_analyses" / "reliability"  # where the commands write it
    beside.mkdir(parents=True)
    pd.DataFrame({"method": ["mc"], "p": [0.25]}).to_csv(beside / "reliability.csv", index=False)
    table = Table("reliability.csv", "P", (Column("method"), Column("p", "1")))
    write_record(beside, "reliability", "P = 0.25", tables=[table])
    unrecorded = tmp_path / "run_analyses" / "old"  # no record: not in the page, but named
    unrecorded.mkdir()
    result = runner.invoke(app, ["report", str(run_dir), "--below", "1.5", "--json"])
    assert result.exit_code == 0, result.output
    obj = json.loads(result.stdout)
    assert obj["report"] == str(tmp_path / "run_report.html")
    assert 'data-key="below_p"' in (tmp_path / "run_report.html").read_text()
    assert obj["directory"] == str(run_dir) and obj["analyses"] == [str(beside)]
    assert [line.split(":")[0] for line in obj["skipped"]] == [str(unrecorded)]
    summary = runner.invoke(app, ["summary", str(run_dir), "--below", "1.5", "--json"])
    assert obj["summary"] == json.loads(summary.stdout)
    assert obj["summary"]["n"] == 300 and obj["summary"]["below"]["x_hz"] == 1.5


def test_run_bad_study_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL_STUDY.replace("low = 5.0e4", "low = 6.0e5"))
    result = runner.invoke(app, ["run", str(bad), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("error: ")
    assert "bad.toml" in result.stderr and "K_t" in result.stderr
    assert not (tmp_path / "o").exists()


def test_the_recorded_study_describes_the_run(small_run):
    from jaxvib.study import parse_study_text

    study, out, _ = small_run
    result = runner.invoke(app, ["summary", str(out), "--study"])
    assert result.exit_code == 0, result.output
    recorded = parse_study_text(result.stdout, source="recorded")
    assert recorded.output_dir == str(out)  # --out, not the file's runs/small
    original = parse_study_text(study.read_text(), source="file")
    assert recorded.content_hash() == original.content_hash()


def test_summary_refuses_a_nan_threshold(small_run):
    _, out, _ = small_run
    result = runner.invoke(app, ["summary", str(out), "--below", "nan"])
    assert result.exit_code == 2 and "--below must be a finite" in result.stderr


def test_summary_of_missing_directory(tmp_path):
    result = runner.invoke(app, ["summary", str(tmp_path / "nothing")])
    assert result.exit_code == 2 and result.stderr.startswith("error: ")


def test_wilson_interval_closed_forms():
    z = norm.ppf(0.975)
    # k = 0: the interval is [0, z^2 / (n + z^2)]
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(z * z / (10 + z * z), rel=1e-12)
    # k = n/2: symmetric about 1/2 with half-width z sqrt(n/4 + z^2/4) / (n + z^2)
    lo, hi = wilson_interval(50, 100)
    half = z * np.sqrt(100 / 4 + z * z / 4) / (100 + z * z)
    assert (lo, hi) == pytest.approx((0.5 - half, 0.5 + half), rel=1e-12)


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
def test_wilson_interval_is_scipys(confidence):
    """The written-out interval against scipy's, over k = 0..n edges and n up to 1e6: both
    evaluate the same closed form of numbers in [0, 1], so they agree to a few ulps."""
    from scipy.stats import binomtest

    for n in (1, 2, 3, 7, 50, 1000, 16384, 10**6):
        for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
            ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
            lo, hi = wilson_interval(k, n, confidence)
            assert abs(lo - ci.low) <= 64 * np.finfo(float).eps, (k, n)
            assert abs(hi - ci.high) <= 64 * np.finfo(float).eps, (k, n)


def test_mlrf_summary_excludes_and_counts_failures():
    mlrf = np.array([10.0, np.nan, 12.0, 14.0, np.nan])
    status = np.array(["ok", "mass_not_pd", "ok", "ok", "no_mode"])
    s = mlrf_summary(mlrf, status, below=13.0)
    assert s.n == 5 and s.n_ok == 3 and s.failed == 2
    assert s.status_counts == {"mass_not_pd": 1, "no_mode": 1, "ok": 3}
    assert s.excluded == {"mass_not_pd": 1, "no_mode": 1}
    assert s.mlrf_mean_hz == 12.0 and s.mlrf_sd_hz == 2.0
    assert s.mlrf_quantiles_hz[0.5] == 12.0
    assert s.below.count == 2 and s.below.p == pytest.approx(2 / 3)
    assert s.below.ci == wilson_interval(2, 3) and s.below.method == "wilson"
    obj = s.to_dict()  # the JSON object: quantile levels as text, lists for tuples
    assert obj["mlrf_quantiles_hz"]["0.5"] == 12.0 and obj["below"]["ci"] == list(s.below.ci)
    assert "rule" not in obj and "warnings" not in obj


def test_mlrf_summary_excludes_unstable_and_ambiguous_rows():
    mlrf = np.array([10.0, -3.0, 1e9, 12.0, np.nan])
    status = np.array(["ok", "unstable", "ambiguous", "ok", "ok"])
    s = mlrf_summary(mlrf, status)
    assert s.n_ok == 2 and s.mlrf_mean_hz == 11.0 and s.mlrf_max_hz == 12.0
    assert s.excluded == {"ambiguous": 1, "unstable": 1, "ok_not_finite": 1}
    with pytest.raises(ValueError, match="finite"):
        mlrf_summary(mlrf, status, below=float("nan"))
