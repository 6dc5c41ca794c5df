"""What the commands share, written once in ``jaxvib.cli.common`` and ``jaxvib.cli.progress``:
the input checks' messages, the answer's text, the compute-then-write block and its progress
line, an OS error while writing as one usage error."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from jaxvib.cli.common import (
    UsageError,
    check_confidence,
    check_minimums,
    check_positive,
    check_table_format,
    echo_lines,
    echo_warnings,
    run_analysis_out,
    writing_to,
)
from jaxvib.cli.progress import Progress, compute_and_write


def test_check_minimums_names_the_first_value_below_its_floor():
    check_minimums(("--a", 2, 2), ("--b", 0, 0))
    with pytest.raises(UsageError, match=r"^--b must be >= 1; got 0$"):
        check_minimums(("--a", 5, 2), ("--b", 0, 1), ("--c", -1, 0))


@pytest.mark.parametrize("value", [0.0, 1.0, -0.5, float("nan")])
def test_check_confidence_refuses_levels_outside_the_open_unit_interval(value):
    check_confidence(0.95)
    with pytest.raises(UsageError, match=r"^--confidence must be in \(0, 1\); got "):
        check_confidence(value)


def test_check_positive_and_table_format():
    check_positive(None, "--x")
    with pytest.raises(UsageError, match=r"^--x must be > 0; got nan$"):
        check_positive(float("nan"), "--x")
    check_table_format("csv")
    with pytest.raises(UsageError, match=r"^--format must be parquet or csv; got 'xls'$"):
        check_table_format("xls")


def test_echo_lines_and_warnings(capsys):
    echo_lines(["a", "b"], wrote=[Path("x.csv"), "y.png"])
    echo_lines(["c"])  # nothing written: no 'wrote' line
    echo_warnings(["late"], prefix="skipped ")
    out, err = capsys.readouterr()
    assert out == "a\nb\nwrote x.csv, y.png\nc\n"
    assert err == "warning: skipped late\n"


def test_writing_to_turns_an_os_error_into_one_usage_error_naming_the_folder(tmp_path):
    with pytest.raises(UsageError, match=rf"^{tmp_path}: \[Errno 28\] disk full$"):
        with writing_to(tmp_path):
            raise OSError(28, "disk full")


def test_compute_and_write_writes_in_its_own_phase_then_prints_the_final_line(monkeypatch):
    stream = io.StringIO()
    seen = []

    class Recording(Progress):
        def __init__(self, command, **kwargs):
            super().__init__(command, stream=stream, **kwargs)
            seen.append(self)

    monkeypatch.setattr("jaxvib.cli.progress.Progress", Recording)

    def compute(bar):
        bar.step("computing", 3, 3)
        return "result"

    def write(result):
        assert seen[0].phase_name == "writing the tables" and not stream.getvalue()
        return {"table": f"{result}.csv"}

    res, files = compute_and_write("demo", "units", live=True, compute=compute, write=write,
                                   writing="writing the tables")  # fmt: skip
    assert (res, files) == ("result", {"table": "result.csv"})
    assert stream.getvalue().startswith("demo: done, 3/3 units in ")  # not a terminal: one line


def test_run_analysis_out_is_beside_the_run_never_inside(tmp_path):
    run = tmp_path / "run"
    assert run_analysis_out(None, run, "analyse") == tmp_path / "run_analyses" / "analyse"
    assert run_analysis_out(tmp_path / "mine", run, "analyse") == tmp_path / "mine"


def test_wait_timeout_default_is_the_locks():
    # the CLI spells the default out so that --help does not import the store
    from jaxvib.cli.common import WAIT_TIMEOUT_S
    from jaxvib.store.lock import WAIT_DEFAULT_S

    assert WAIT_TIMEOUT_S == WAIT_DEFAULT_S
