"""Every output path and every bad flag value is refused before any work: one ``error:`` line
on stderr, exit code 2, nothing written.

"Before any work" is checked by what is left behind (no folder created, no file written) and by
the entry points of the work, replaced here by functions that fail the test when called.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from jaxvib.cli import app
from jaxvib.cli.common import UsageError, check_output_path
from jaxvib.cli.progress import Progress
from jaxvib.cli.update import default_out
from jaxvib.models import DEFAULT_MODEL, MODELS
from jaxvib.study import default_study

runner = CliRunner()

STUDY = """
[study]
design = "mc"
n_samples = 64
seed = 1
chunk_size = 64
output_dir = "runs/never"
[vary.K_t]
distribution = "uniform"
low = 5.0e4
high = 5.0e5
"""

# where each command's work starts (the CLI imports them at call time, so patching the module
# attribute reaches the command)
WORK = (
    "jaxvib.driver.run_study",
    "jaxvib.analysis.sweep.run_sweep",
    "jaxvib.analysis.table3_search.run_table3_search",
    "jaxvib.analysis.robust.optimise",
    "jaxvib.analysis.robust.problem_from_study",
    "jaxvib.analysis.updating.update",
    "jaxvib.analysis.updating.make_target",
    "jaxvib.evaluate.analyse",
    "jaxvib.store.read_results",
    "jaxvib.report.html.write_report",
    "jaxvib.analysis.study_sensitivity.study_sensitivity",
    "jaxvib.analysis.shapley.study_shapley",
    "jaxvib.analysis.morris.study_morris",
)


@pytest.fixture(autouse=True)
def no_work(monkeypatch):
    def started(*args, **kwargs):
        raise AssertionError("the command started its work before refusing")

    for target in WORK:  # by module: a package may export a function of its module's name
        module, _, name = target.rpartition(".")
        monkeypatch.setattr(importlib.import_module(module), name, started)


@pytest.fixture
def study(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text(STUDY)
    return path


def _refused(args: list[str]) -> str:
    result = runner.invoke(app, args)
    assert result.exit_code == 2, (args, result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), (args, result.stderr)
    assert "Traceback" not in result.output
    return lines[0]


def _output_cases(tmp: Path, study: Path) -> list[tuple[list[str], str]]:
    a_dir = tmp / "a_dir"
    a_dir.mkdir(exist_ok=True)
    a_file = tmp / "a_file"
    a_file.write_text("x")
    missing = tmp / "no" / "such"
    return [
        (["run", str(study), "--out", "/proc/x"], "cannot write"),
        (["run", str(study), "--out", str(a_file)], "not a directory"),
        (["run", str(study), "--out", str(a_file / "sub")], "not a directory"),
        (["summary", str(tmp), "--hist", str(a_dir)], "is a directory"),
        (["summary", str(tmp), "--hist", str(tmp / "h")], ".png"),
        (["summary", str(tmp), "--hist", str(missing / "h.png")], "does not exist"),
        (["summary", str(tmp), "--hist", "/proc/nope/h.png"], "does not exist"),
        (["summary", str(tmp), "--hist", "/proc/h.png"], "cannot write"),
        (["sweep", "--param", "K_t", "--values", "1e5", "--out", "/proc/x.csv"], "cannot write"),
        (["sweep", "--param", "K_t", "--values", "1e5", "--out", str(a_dir)], "is a directory"),
        (["sweep", "--param", "K_t", "--values", "1e5", "--out", str(tmp / "x.txt")], ".csv"),
        (["sweep", "--param", "K_t", "--values", "1e5", "--figure", "/proc/x.png"], "cannot"),
        (["table3", "--out", "/proc/t3"], "cannot write"),
        (["sensitivity", str(study), "--out", "/proc/s"], "cannot write"),
        (["shapley", str(study), "--out", "/proc/s"], "cannot write"),
        (["morris", str(study), "--out", str(a_file)], "not a directory"),
        (["optimise", str(study), "-d", "K_t", "--out", "/proc/r"], "cannot write"),
        (["update", "-t", "mode:18=10.86", "--fit", "K_t", "--out", "/proc/u"], "cannot write"),
        (["report", str(tmp), "--out", str(a_dir)], "is a directory"),
        (["report", str(tmp), "--out", "/proc/r.html"], "cannot write"),
        (["report", str(tmp), "--out", str(tmp / "r.txt")], ".html"),
    ]


def test_every_output_path_is_refused_before_any_work(tmp_path, study):
    cases = _output_cases(tmp_path, study)
    before = set(tmp_path.rglob("*"))
    for args, words in cases:
        line = _refused(args)
        assert words in line, (args, line)
    assert set(tmp_path.rglob("*")) == before  # nothing created, probes removed


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", "--below", "-1"], "--below"),
        (["run", "--below", "inf"], "--below"),
        (["run", "--connect-timeout", "nan"], "--connect-timeout"),
        (["run", "--model", "nosuch"], "--model: unknown model 'nosuch'"),
        (["summary", ".", "--below", "-1"], "--below"),
        (["modes", "--top", "-3"], "--top"),
        (["optimise", "-d", "K_t", "--statistic", "prob-below", "--below", "inf"], "--below"),
        (["update", "-t", "mode:18=inf", "--fit", "K_t"], "finite"),
        (["modes", "--top", "0"], "--top"),
        (["sweep", "--param", "K_t", "--range", "1e5:2e5:1000000000000"], "GiB"),
    ],
)
def test_bad_flag_values_are_refused_before_any_work(args, words):
    assert words in _refused(args)


def test_update_out_defaults_beside_the_run_of_the_models_study(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for model in MODELS.values():
        run = Path(default_study(model.name).output_dir)
        assert default_out(model) == run.with_name(run.name + "_update")
    expected = default_out(MODELS[DEFAULT_MODEL])
    expected.parent.mkdir(parents=True, exist_ok=True)
    expected.write_text("x")  # the default is checked before any work, as a given --out is
    line = _refused(["update", "-t", "mode:18=10.86", "--fit", "K_t"])
    assert line == f"error: --out {expected}: exists and is not a directory"


def test_a_writable_output_passes_and_leaves_nothing(tmp_path):
    assert check_output_path(tmp_path / "new" / "deeper", "--out", directory=True)
    assert check_output_path(tmp_path / "h.png", "--hist", suffixes=(".png",))
    assert list(tmp_path.iterdir()) == []
    fifo = tmp_path / "fifo.png"
    os.mkfifo(fifo)
    with pytest.raises(UsageError, match="not a regular file"):
        check_output_path(fifo, "--hist", suffixes=(".png",))


def test_progress_prints_one_final_line_off_a_terminal(tmp_path):
    log = (tmp_path / "log").open("w+")
    with Progress("run", unit="samples", stream=log) as bar:
        bar.phase("compiling")
        bar.update(0, 100)
        bar.phase("computing")
        bar.update(100, 100)
        bar.detail = "on inprocess"
    log.seek(0)
    lines = log.read().splitlines()
    assert len(lines) == 1 and "\r" not in lines[0]
    assert lines[0].startswith("run: done, 100/100 samples in ") and lines[0].endswith(
        "; on inprocess"
    )


def test_progress_rate_and_eta_count_the_whole_run():
    """Rate and ETA from the command's start: time spent before the first unit (the compile)
    is in them, so the ETA is the whole run's pace, not the fastest chunk's."""
    bar = Progress("run", unit="samples", live=False, stream=open(os.devnull, "w"))
    bar.elapsed = lambda: 12.5  # 10 s of compile, then 100 samples in 2.5 s
    bar.update(100, 300)
    assert bar.rate() == 8.0 and bar.eta() == 25.0
    assert "100/300 samples  8 samples/s" in bar._counts()[0]
    assert bar._counts()[1] == "ETA 0:00:25"
    bar.close()


def test_a_failure_before_any_unit_adds_no_line(tmp_path):
    log = (tmp_path / "log").open("w+")
    with pytest.raises(RuntimeError), Progress("run", stream=log):
        raise RuntimeError("refused")
    log.seek(0)
    assert log.read() == ""


def test_help_shows_no_type_for_a_flag():
    """A flag takes no value, so the help prints no ``<bool>`` beside it (typer 0.29 did); an
    option that takes one still shows its type."""
    for command in ("run", "summary", "modes", "sensitivity", "reliability"):
        result = CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "120"})
        assert result.exit_code == 0, result.output
        assert "--help" in result.output and "<bool>" not in result.output
        assert any(t in result.output for t in ("<float>", "<int>", "<path>")), command


def test_help_prints_brackets_as_written():
    """The help is rich markup: an unescaped ``jaxvib[dask]`` would print as ``jaxvib``."""
    result = CliRunner().invoke(app, ["run", "--help"], env={"COLUMNS": "200"})
    assert "(needs jaxvib[dask];" in result.output


def test_reliability_refuses_an_infinite_threshold_and_a_bad_out_before_any_solve(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for args in (["--below", "inf"], ["--below", "0.3", "--out", str(blocker / "sub")]):
        result = CliRunner().invoke(app, ["reliability", *args])
        assert result.exit_code == 2, result.output
        assert result.output.count("error:") == 1
