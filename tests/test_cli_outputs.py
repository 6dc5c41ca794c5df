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
from jaxvib.cli.common import UsageError, check_output_path, model_analysis_out
from jaxvib.cli.progress import WIDTH, Progress
from jaxvib.models import DEFAULT_MODEL, MODELS
from jaxvib.store.layout import analysis_dir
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
    "jaxvib.analysis.reliability.reliability",
)


# modules that import a patched function by name at their import: imported before the
# patching, so none of them keeps the stand-in for the tests after this file
BY_NAME = ("jaxvib.analysis.active", "jaxvib.report.html", "jaxvib.report.reliability")


@pytest.fixture(autouse=True)
def no_work(monkeypatch):
    def started(*args, **kwargs):
        raise AssertionError("the command started its work before refusing")

    for module in BY_NAME:
        importlib.import_module(module)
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
    return [
        (["run", str(study), "--out", "/proc/x"], "cannot write"),
        (["run", str(study), "--out", str(a_file)], "not a directory"),
        (["run", str(study), "--out", str(a_file / "sub")], "not a directory"),
        (["summary", str(tmp), "--hist", str(a_dir)], "is a directory"),
        (["summary", str(tmp), "--hist", str(tmp / "h")], ".png"),
        (["summary", str(tmp), "--hist", str(a_file / "h.png")], "not a directory"),
        (["summary", str(tmp), "--hist", "/proc/nope/h.png"], "cannot write"),
        (["report", str(tmp), "--out", str(a_file / "r.html")], "not a directory"),
        (["analyse", str(tmp), "--out", "/proc/a"], "cannot write"),
        (["reliability", str(study), "--below", "1", "--out", "/proc/rel"], "cannot write"),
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


@pytest.mark.parametrize("command", ["update", "table3"])
def test_model_commands_default_beside_the_run_of_the_models_study(tmp_path, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    for model in MODELS.values():
        run = Path(default_study(model.name).output_dir)
        expected = analysis_dir(run, command)
        assert model_analysis_out(None, model, command) == expected
        assert run.name + "_analyses" in expected.parts  # beside the run, never inside
    expected = model_analysis_out(None, MODELS[DEFAULT_MODEL], command)
    assert not expected.parent.exists()  # checked, not created
    expected.parent.mkdir(parents=True)
    expected.write_text("x")  # the default is checked before any work, as a given --out is
    args = {"update": ["update", "-t", "mode:18=10.86", "--fit", "K_t"], "table3": ["table3"]}
    line = _refused(args[command])
    assert line == f"error: --out {expected}: exists and is not a directory"


def test_a_writable_output_passes_and_leaves_nothing(tmp_path):
    """Missing parents are no error, for a file as for a folder (the writer creates them);
    checking creates nothing."""
    assert check_output_path(tmp_path / "new" / "deeper", "--out", directory=True)
    assert check_output_path(tmp_path / "h.png", "--hist", suffixes=(".png",))
    assert check_output_path(tmp_path / "new" / "deeper" / "h.png", "--hist", suffixes=(".png",))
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


class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_progress_rate_and_eta_leave_the_compile_out(tmp_path):
    """The compiling phase (which ends with the first chunk's count) counts no rate; the rate
    and ETA are those of the work after it, and the final line names the compile's time."""
    log = (tmp_path / "log").open("w+")
    bar = Progress("run", unit="samples", stream=log)
    bar.elapsed = clock = _Clock()
    bar.phase("compiling and computing the first chunk")
    clock.now = 10.0  # 10 s of compile, the first 100 samples with it
    bar.step("computing", 100, 500)
    assert bar.rate() == 0.0 and bar.eta() is None  # no rate from one point
    clock.now = 12.0  # then 100 samples in 2 s: 50/s, 300 left
    bar.step("computing", 200, 500)
    assert bar.rate() == 50.0 and bar.eta() == 6.0
    assert "200/500 samples  50/s  ETA 6.0 s  0:12" in bar.line()
    clock.now = 18.0
    bar.step("computing", 500, 500)
    bar.close()
    log.seek(0)
    assert log.read() == (
        "run: done, 500/500 samples in 18.0 s (start-up 10.0 s; 50/s after it, 27.8/s overall)\n"
    )


def test_a_new_total_starts_a_new_rate():
    bar = Progress("reliability", unit="steps", live=False, stream=open(os.devnull, "w"))
    bar.elapsed = clock = _Clock()
    bar.step("compiling and Monte Carlo", 0)
    clock.now = 5.0
    bar.step("F = 1 Hz: FORM", 0, 4)
    clock.now = 7.0
    bar.step("F = 1 Hz: IS", 1, 4)
    assert bar.rate() == 0.5 and bar.eta() == 6.0  # one step in 2 s, not in 7 s
    clock.now = 8.0
    bar.step("evaluating N = 32", 10, 100)  # other units: counted afresh from here
    assert bar.rate() == 0.0


def test_progress_line_fits_80_columns_whatever_the_phase():
    bar = Progress("sensitivity", unit="evaluations", live=False, stream=open(os.devnull, "w"))
    bar.elapsed = clock = _Clock()
    bar.phase("compiling and evaluating the first step of a phase with a very long name indeed")
    assert len(bar.line(200)) <= WIDTH - 1 and bar.line(200).startswith("sensitivity: compil")
    bar.step("evaluating", 123456, 9999999)
    clock.now = 3725.0
    bar.step("evaluating", 223456, 9999999)
    for width in (40, 80, 200):
        line = bar.line(width)
        assert len(line) <= min(width, WIDTH) - 1, line
    assert "1:02:05" in bar.line(80)  # the elapsed field is kept whole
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


def _command_paths(group, prefix=()) -> list[tuple[str, ...]]:
    paths = []
    for name, command in group.commands.items():
        if hasattr(command, "commands"):  # a group (typer's own, whatever click it wraps)
            paths += _command_paths(command, (*prefix, name))
        else:
            paths.append((*prefix, name))
    return paths


@pytest.mark.parametrize("columns", [60, 100])
def test_no_help_text_breaks_mid_sentence(columns):
    """Each paragraph of a command's description is filled to the terminal's width: a line
    followed by another of its paragraph is full (the next word would not have fit). A
    docstring's own line breaks, kept by typer, broke lines short wherever the terminal was
    not as wide as the source."""
    import typer.main

    paths = _command_paths(typer.main.get_command(app))
    assert ("sensitivity",) in paths and ("cache", "info") in paths
    for path in paths:
        result = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": str(columns)})
        assert result.exit_code == 0, (path, result.output)
        lines = result.output.splitlines()
        start = next(i for i, line in enumerate(lines) if "Usage:" in line) + 1
        stop = next(i for i, line in enumerate(lines) if line.startswith("╭"))
        block = [line.strip() for line in lines[start:stop]]
        for line, following in zip(block, block[1:], strict=False):
            if line and following:
                assert len(line) + 1 + len(following.split()[0]) > columns - 2, (path, line)


def test_report_of_a_missing_directory_names_the_directory_not_out(tmp_path):
    """The default --out is named after the directory, so a missing directory must be the
    error, before --out is looked at."""
    line = _refused(["report", str(tmp_path / "no" / "run")])
    assert line == f"error: {tmp_path / 'no' / 'run'}: no such results directory"


def test_a_count_without_a_total_shows_no_eta(tmp_path):
    """update counts residual evaluations up to a maximum it rarely reaches: no total, so no
    bar and no ETA promising the maximum; the final line gives the count."""
    log = (tmp_path / "log").open("w+")
    bar = Progress("update", unit="evaluations", stream=log)
    bar.elapsed = clock = _Clock()
    bar.step("compiling and calibrating", 0)
    clock.now = 4.0
    bar.step("calibrating", 1)
    clock.now = 5.0
    bar.step("calibrating", 11)
    assert bar.eta() is None and bar.rate() == 10.0
    assert "11 evaluations  10/s  0:05" in bar.line() and "ETA" not in bar.line()
    bar.close()
    log.seek(0)
    assert log.read().startswith(
        "update: done, 11 evaluations in 5.0 s (start-up 4.0 s; 10/s after it, 2.2/s overall)"
    )
