"""Inputs refused in one line before any work (issue 28 G9): study and parameter files over
the size bound, nested too deep, or not regular files; a lognormal whose tails leave the
physical range; run options checked before the run directory is written; a bounded wait for
a scheduler. No JAX is started: every case is refused first."""

from __future__ import annotations

import os

import pytest
from typer.testing import CliRunner

from jaxvib.cli import app
from jaxvib.driver import run_study
from jaxvib.driver.executors import ExecutorError
from jaxvib.params import MAX_INPUT_BYTES, MAX_INPUT_DEPTH, ParameterError, toml_depth
from jaxvib.study import StudyError, default_study, load_study, parse_study_text

HEAD = '[study]\nn_samples = 64\noutput_dir = "unused"\n'
K_T = '[vary.K_t]\ndistribution = "uniform"\nlow = 1e4\nhigh = 2e4\n'


def _one_line(result, *parts):
    assert result.exit_code == 2, result.output
    line = result.stderr.strip()
    assert "\n" not in line and line.startswith("error: "), line
    for part in parts:
        assert part in line, line
    return line


@pytest.fixture
def deep(tmp_path):
    """The issue's repro: a study of 100000 nested arrays (tomllib recursed into a
    RecursionError traceback)."""
    path = tmp_path / "deep.toml"
    path.write_text(HEAD + K_T + "[fixed]\nK_SF = " + "[" * 100_000 + "1" + "]" * 100_000 + "\n")
    return path


@pytest.fixture
def big(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text(HEAD + K_T + "# " + "x" * MAX_INPUT_BYTES + "\n")
    return path


def test_a_study_file_over_the_bounds_is_refused_naming_it(deep, big, tmp_path):
    with pytest.raises(StudyError, match=r"deep.toml: arrays or inline tables nested 100000"):
        load_study(deep)
    with pytest.raises(StudyError, match=r"big.toml: larger than 1048576 bytes \(1 MiB\)"):
        load_study(big)
    with pytest.raises(StudyError, match="recorded: larger than 1048576 characters"):
        parse_study_text(big.read_text(), source="recorded")  # a manifest's study text too
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)  # opened without waiting for a writer, then refused
    with pytest.raises(StudyError, match=r"fifo.toml: cannot read the study file \(it is a FIFO"):
        load_study(fifo)


def test_the_cli_refuses_dev_zero_and_deep_files_in_one_line(deep):
    runner = CliRunner()
    _one_line(runner.invoke(app, ["run", "/dev/zero"]), "/dev/zero: cannot read the study file",
              "a character device")  # fmt: skip
    _one_line(runner.invoke(app, ["modes", "--params", "/dev/zero"]),
              "/dev/zero: cannot read the parameter file", "a character device")  # fmt: skip
    _one_line(runner.invoke(app, ["run", str(deep)]), "deep.toml", "nested 100000 deep")
    _one_line(runner.invoke(app, ["modes", "--params", str(deep)]), "deep.toml", "nested")


def test_a_parameter_file_over_the_bounds_is_refused(big):
    from jaxvib.models import get_model
    from jaxvib.params import read_user_file

    with pytest.raises(ParameterError, match=r"big.toml: larger than 1048576 bytes"):
        read_user_file(big, get_model("howitzer").reference_parameters())


def test_the_depth_scan_skips_strings_and_comments():
    text = (
        "a = [[1, 2], [3]]\n[t]\nb = \"[[[[\" # [[[[[[\nc = '''[[[['''\n"
        'd = {x = [1]}\ne = "q\\"[[[["\n[[u]]\n'
    )
    assert toml_depth(text) == 2
    assert toml_depth("m = " + "[" * (MAX_INPUT_DEPTH + 1) + "]" * (MAX_INPUT_DEPTH + 1)) == 17
    default_study()  # the built-in studies pass the bound (a correlation matrix: 2 deep)


@pytest.mark.parametrize(
    "entry, message",
    [
        # the repro: 2927 of 8192 rows with m_dv outside [1 g, 1e6 t] were computed
        ('[vary.m_dv]\ndistribution = "lognormal"\nsigma = 15\n',
         "m_dv is a mass and must lie in [0.001, 1e+09] kg; the 1e-09 quantile gives 1.1"),
        # K_S below 1 mN/m in its lower tail (median 5e4 N/m, sigma 3: 5e4 exp(-18) ~ 7.6e-4)
        ('[vary.K_S]\nsame = ["K_SM", "K_SB"]\ndistribution = "lognormal"\nmedian = 5e4\n'
         "sigma = 3\n", "K_SM is a stiffness and must lie in [0.001, 1e+12] N/m; the 1e-09"),
        ('[vary.m_dv]\ndistribution = "lognormal"\nmedian = 1e8\nsigma = 0.5\n',
         "the 1 - 1e-09 quantile gives 20063525"),
    ],
)  # fmt: skip
def test_a_lognormal_whose_tails_leave_the_physical_range_is_refused(entry, message):
    with pytest.raises(StudyError, match=r"\[vary\.\w+\] ") as info:
        parse_study_text(HEAD + entry, source="tails.toml")
    assert message in str(info.value)


def test_the_tail_points_are_scipys_quantiles():
    """The closed form (stdlib NormalDist, no scipy in a study's validation) against
    scipy.stats.lognorm's ppf and isf at 1e-9: both are float64 evaluations of
    median exp(-+ z sigma), z to ~1 ulp, so 1e-12 relative covers exp's amplification
    (sigma z ~ 30 at most here)."""
    from scipy import stats

    from jaxvib.study.checks import _checked_points
    from jaxvib.study.spec import VariedParameter

    for median, sigma in ((1308.0, 0.05), (5e4, 3.0), (1e8, 0.5), (2.0, 5.0)):
        vp = VariedParameter("m", {"m": 0.0}, "lognormal", {"median": median, "sigma": sigma})
        low, high = _checked_points(vp, 0.0).values()
        dist = stats.lognorm(s=sigma, scale=median)
        assert low == pytest.approx(dist.ppf(1e-9), rel=1e-12)
        assert high == pytest.approx(dist.isf(1e-9), rel=1e-12)


def test_a_lognormal_inside_its_range_is_kept():
    study = parse_study_text(
        HEAD + '[vary.m_dv]\ndistribution = "lognormal"\nsigma = 0.5\n', source="ok.toml"
    )
    assert study.varied[0].args["sigma"] == 0.5


@pytest.mark.parametrize(
    "options, message",
    [
        (["--executor", "bogus"], "--executor: unknown executor 'bogus'"),
        (["--processes", "0"], "--processes (-j) must be an integer >= 1; got 0"),
        (["-j", "-2"], "--processes (-j) must be an integer >= 1; got -2"),
        (["--workers", "-1"], "--workers must be an integer >= 0 (0: one per core); got -1"),
        (["--connect-timeout", "1e308"], "--connect-timeout must be a number of seconds in (0, "),
        (["--connect-timeout", "inf"], "--connect-timeout must be a number of seconds"),
        (["--workers", "2", "--scheduler", "tcp://x:1"], "give --workers or --scheduler, not both"),
        (["--wait", "--wait-timeout", "1e9"], "--wait-timeout must be in [0, 604800] s; got 1"),
        (["--wait-timeout", "nan"], "--wait-timeout must be in [0, 604800] s; got nan"),
    ],
)  # fmt: skip
def test_run_options_are_refused_before_the_directory_is_written(options, message, tmp_path):
    """The repro: --executor bogus, --processes 0 and -j -2 were refused only after
    DIR/_jaxvib (the lock and a manifest binding DIR to a chunk size) was written."""
    fresh, existing = tmp_path / "fresh", tmp_path / "existing"
    existing.mkdir()
    for out in (fresh, existing):
        result = CliRunner().invoke(app, ["run", "-n", "64", "--out", str(out), *options])
        _one_line(result, message)
    assert not fresh.exists() and list(existing.iterdir()) == []


def test_verify_refuses_an_unbounded_wait_before_any_work(tmp_path):
    result = CliRunner().invoke(app, ["verify", str(tmp_path), "--wait", "--wait-timeout", "inf"])
    _one_line(result, "--wait-timeout must be in [0, 604800] s; got inf")
    assert list(tmp_path.iterdir()) == []


def test_run_study_checks_its_options_before_opening_the_directory(tmp_path):
    study, out = default_study().replace(n_samples=64, chunk_size=64), tmp_path / "run"
    for kwargs in ({"executor": "bogus"}, {"processes": 0}, {"connect_timeout": float("inf")}):
        with pytest.raises(ExecutorError):
            run_study(study, out, **kwargs)
    assert not out.exists()
