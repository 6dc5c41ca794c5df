"""Every command of the CLI against ONE small run directory, run as a user runs it: stderr on a
pseudo-terminal (python's pty module), from the folder that holds the run.

- The one output rule: after every command, ``DIR`` still reads as the same dataset in pandas,
  pyarrow.dataset, polars and DuckDB, nothing was added inside it, and each analysis wrote
  where the rule says (``DIR_analyses/<command>/``, ``DIR_report.html``).
- The one progress contract: each long command draws at least one live line before its final
  line, every live line fits 80 columns, ``--no-progress`` draws none, and the ETA ``run``
  shows at 25 % of its work is within a factor 1.5 of the time that was actually left.

The half-car model keeps it cheap (4 DOF: each compile is short); the run is its built-in
study at ``runs/halfcar``, so the commands that take only ``--model`` (update, table3) write
beside it too.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pandas as pd
import pytest

from jaxvib.models import MODELS

COLUMNS = 80
RUN = Path("runs/halfcar")
N_ROWS = 1024
ETA_ROWS = 32768
LONG = ("analyse", "sensitivity", "shapley", "morris", "reliability", "optimise", "update",
        "table3", "sweep")  # fmt: skip
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")

# one interpreter runs the commands one after the other (one JAX start), each announced on
# stderr, so the parent can cut the terminal's output into one piece per command
CHILD = """
import json, sys
from jaxvib.cli import app
for name, args in json.loads(sys.argv[1]):
    print(f"@@@ {name}", file=sys.stderr, flush=True)
    try:
        app(args)
    except SystemExit as exc:
        print(f"@@@ rc {exc.code}", file=sys.stderr, flush=True)
"""

TABLE3_TOML = """
[sweeps.front]
label = "Front spring stiffness (kN/m)"
unit = "kN/m"
si_unit = "N/m"
to_si = 1000.0
baseline = 40.0
appendix = "k_f"
default_reading = "spring"

[sweeps.front.readings.spring]
input = "k_f"
targets = { k_f = 0.0 }
"""
TABLE3_CSV = "sweep,value,value_unit,mlrf_hz\nfront,30,kN/m,1.2\nfront,40,kN/m,1.26\n"


def _commands() -> list[tuple[str, list[str]]]:
    """Every command but ``run`` (made before), with tiny sizes; ``study.toml`` is the run's."""
    s, m = "study.toml", ["--model", "halfcar"]
    return [
        ("summary", ["summary", str(RUN), "--below", "1.2"]),
        ("analyse", ["analyse", str(RUN), "--boot", "10", "--gd-boot", "2", "--hsic-rows", "40",
                     "--hsic-permutations", "0"]),
        ("sensitivity", ["sensitivity", s, "--n", "16", "--bootstrap", "10"]),
        ("shapley", ["shapley", s, "--permutations", "4", "--n-var", "32", "--inner", "2"]),
        ("morris", ["morris", s, "-r", "4", "--bootstrap", "10"]),
        ("reliability", ["reliability", s, "--below", "300", "--mc", "256", "--is", "0",
                         "--subset", "0", "--nais", "0", "--no-sorm"]),
        ("optimise", ["optimise", s, "-d", "m_b", "--n", "8", "--n-verify", "0", "--max-iter",
                      "2"]),
        ("update", ["update", *m, "-t", "body-pitch=1.3", "--fit", "k_f"]),
        ("table3", ["table3", *m, "--data", "t3.toml", "-r", "body-pitch"]),
        ("sweep", ["sweep", *m, "--param", "k_f", "--values", "3e4,4e4,5e4"]),
        ("sweep-quiet", ["sweep", *m, "--param", "k_f", "--values", "3e4,4e4", "--no-progress"]),
        ("modes", ["modes", *m]),
        ("gradient", ["gradient", *m, "--top", "3"]),
        ("params", ["params", *m]),
        ("docs", ["docs"]),
        ("cache", ["cache", "info"]),
        ("report", ["report", str(RUN)]),
    ]  # fmt: skip


def _cpu_seconds(pid: int) -> float:
    """CPU time (user + system, every thread) the process ``pid`` has used so far; it reads
    the same once the process has exited and until it is waited for."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _pty_run(argv: list[str], cwd: Path) -> tuple[list[tuple[float, str, float]], int]:
    """Run ``argv`` with stderr on a pseudo-terminal of 80 columns; every line the terminal
    received (ANSI codes removed, cut at carriage returns) with the time it arrived and the
    CPU seconds the child had used then (its own pace, whatever else the machine runs)."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, COLUMNS, 0, 0))
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": str(COLUMNS)}
    env.pop("NO_COLOR", None)
    with open(cwd / "stdout.txt", "a") as stdout:
        proc = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.DEVNULL, stdout=stdout,
                                stderr=slave, env=env)  # fmt: skip
    os.close(slave)
    lines, t0, pending = [], time.perf_counter(), ""
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        now, cpu = time.perf_counter() - t0, _cpu_seconds(proc.pid)
        text = pending + ANSI.sub("", data.decode("utf-8", errors="replace"))
        *done, pending = re.split(r"[\r\n]", text)
        lines += [(now, line, cpu) for line in done if line.strip()]
    os.close(master)
    if pending.strip():
        lines.append((time.perf_counter() - t0, pending, _cpu_seconds(proc.pid)))
    return lines, proc.wait(timeout=60)


def _pieces(lines: list[tuple[float, str, float]]) -> tuple[dict[str, list[str]], dict[str, float]]:
    """Each command's lines, and the seconds each took (printed by the first test: where the
    suite's time goes)."""
    out, starts, name = {}, {}, None
    for t, line, _ in lines:
        if line.startswith("@@@ ") and not line.startswith("@@@ rc"):
            name = line[4:].strip()
            out[name], starts[name] = [], t
        elif name is not None:
            out[name].append(line)
    names, end = list(starts), lines[-1][0] if lines else 0.0
    times = {n: (starts[names[i + 1]] if i + 1 < len(names) else end) - starts[n]
             for i, n in enumerate(names)}  # fmt: skip
    return out, times


def _frames(run: Path) -> dict[str, pd.DataFrame]:
    """The run as each reader sees it, rows in sample order."""
    import duckdb
    import polars as pl
    import pyarrow.dataset as ds

    frames = {
        "pandas": pd.read_parquet(run),
        "pyarrow.dataset": ds.dataset(run, format="parquet").to_table().to_pandas(),
        "polars": pl.read_parquet(str(run / "*.parquet")).to_pandas(),
        "duckdb": duckdb.sql(f"SELECT * FROM read_parquet('{run}/*.parquet')").df(),
    }
    return {k: f.sort_values("sample_id").reset_index(drop=True) for k, f in frames.items()}


def _listing(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """``run`` of the half-car's built-in study (sized for the ETA check) on a terminal, the
    dataset as read then, then every other command on a terminal."""
    cwd = tmp_path_factory.mktemp("every")
    study = MODELS["halfcar"].default_study_text()
    study = re.sub(r"n_samples = \d+", f"n_samples = {N_ROWS}", study)
    study = re.sub(r"chunk_size = \d+", "chunk_size = 512", study)
    (cwd / "study.toml").write_text(study)
    (cwd / "t3.toml").write_text(TABLE3_TOML)
    (cwd / "t3.csv").write_text(TABLE3_CSV)
    cli = [sys.executable, "-m", "jaxvib", "run", "study.toml"]
    lines, rc = _pty_run(cli, cwd)
    assert rc == 0, lines
    # the ETA check needs a run of some seconds (64 chunks): elsewhere, the same program
    run_lines, rc = _pty_run([*cli, "-n", str(ETA_ROWS), "--out", "eta"], cwd)
    assert rc == 0, run_lines
    before, inside = _frames(cwd / RUN), _listing(cwd / RUN)
    lines, rc = _pty_run([sys.executable, "-c", CHILD, json.dumps(_commands())], cwd)
    pieces, times = _pieces(lines)
    return {"cwd": cwd, "run": run_lines, "before": before, "inside": inside,
            "pieces": pieces, "times": times, "rc": rc}  # fmt: skip


def test_every_command_ran(session):
    print("seconds per command:", {k: round(v, 1) for k, v in session["times"].items()})
    assert session["rc"] == 0
    assert set(session["pieces"]) == {name for name, _ in _commands()}
    for name, piece in session["pieces"].items():
        assert not any(line.startswith("error:") for line in piece), (name, piece)
        assert piece[-1] == "@@@ rc 0", (name, piece)


def test_the_run_directory_reads_the_same_everywhere_after_every_command(session):
    run = session["cwd"] / RUN
    after = _frames(run)
    assert _listing(run) == session["inside"]  # nothing added inside DIR
    for reader, frame in after.items():
        assert len(frame) == N_ROWS, reader
        pd.testing.assert_frame_equal(frame, session["before"][reader], check_dtype=False)
        assert list(frame.columns) == list(after["pandas"].columns), reader


def test_each_analysis_writes_where_the_rule_says(session):
    cwd = session["cwd"]
    beside = cwd / "runs" / "halfcar_analyses"
    expected = {
        "analyse": "given_data.parquet",
        "sensitivity": "sobol.parquet",
        "shapley": "shapley.parquet",
        "morris": "morris.parquet",
        "reliability": "reliability.parquet",
        "optimise": "history.parquet",
        "update": "update.parquet",
        "table3": "REPORT.md",
    }
    for command, name in expected.items():
        folder = beside / command
        assert folder.is_dir(), (command, sorted(p.name for p in beside.iterdir()))
        assert any(p.name == name for p in folder.rglob("*")), (command, _listing(folder))
    assert sorted(p.name for p in beside.iterdir()) == sorted(expected)
    assert (cwd / "runs" / "halfcar_report.html").stat().st_size > 0
    assert sorted(p.name for p in (cwd / "runs").iterdir()) == [
        "halfcar", "halfcar_analyses", "halfcar_report.html"
    ]  # fmt: skip


def _final(command: str, piece: list[str]) -> int:
    """Index of ``command``'s final line (``command: done ...``) in ``piece``."""
    finals = [i for i, line in enumerate(piece) if line.startswith(f"{command}: done")]
    assert len(finals) >= 1, (command, piece)
    return finals[-1]


@pytest.mark.parametrize("name", LONG)
def test_each_long_command_shows_a_live_line_before_it_ends(session, name):
    piece = session["pieces"][name]
    end = _final(name, piece)
    live = [line for line in piece[:end] if line.startswith(f"{name}: ")]
    assert live, (name, piece)
    assert all(len(line) <= COLUMNS for line in live), [x for x in live if len(x) > COLUMNS]


def test_no_progress_draws_no_live_line(session):
    piece = session["pieces"]["sweep-quiet"]
    drawn = [line for line in piece if line.startswith("sweep: ")]
    assert len(drawn) == 1 and drawn[0].startswith("sweep: done"), piece


def test_reliability_warns_of_a_threshold_above_every_sample(session):
    piece = " ".join(session["pieces"]["reliability"])
    assert "warning: --below 300 Hz is above every one of the 256 Monte-Carlo" in piece


_COUNTS = re.compile(r"(\d+)/(\d+) samples .*ETA (\d+(?:\.\d+)?) s")


def test_run_eta_at_a_quarter_of_the_work_is_within_1_5_of_what_was_left(session):
    """The ETA leaves the compile out: at 25 % of the rows, the time left (till the line
    shows every row done) is within a factor 1.5 of the ETA shown.

    Both sides are counted on the run's own clock: the ETA is the pace the process had while
    its rate was measured (from its first drawn rate to the quarter), and a machine busy with
    other work slows the rest of the run as much as it takes CPU from it, so wall seconds are
    turned into the process's CPU seconds at its pace before and after the quarter (the
    child's own CPU time as each line arrived). On an idle machine both paces are the same
    and this is the wall-clock check itself."""
    lines = [(t, line, cpu) for t, line, cpu in session["run"] if line.startswith("run: ")]
    assert all(len(line) <= COLUMNS for _, line, _ in lines if not line.startswith("run: done"))
    counted = [(t, _COUNTS.search(line), cpu) for t, line, cpu in lines]
    counted = [(t, int(m[1]), int(m[2]), float(m[3]), cpu) for t, m, cpu in counted if m]
    assert counted, lines
    end, cpu_end = next((t, cpu) for t, done, total, _, cpu in counted if done == total)
    t, done, total, eta, cpu = next(c for c in counted if c[1] >= c[2] / 4)
    assert done <= 0.75 * total, counted  # drawn near the quarter, with most work left
    t_rated, _, _, _, cpu_rated = counted[0]
    assert t_rated < t and cpu_rated < cpu, counted  # a rate was shown before the quarter
    pace = (cpu - cpu_rated) / (t - t_rated)  # CPU seconds per second while the ETA was rated
    eta_cpu, left_cpu = eta * pace, cpu_end - cpu
    print(f"run: at {done}/{total} the ETA said {eta} s, {end - t:.2f} s were left; on the "
          f"run's clock {eta_cpu:.2f} s and {left_cpu:.2f} s")  # fmt: skip
    assert left_cpu / 1.5 <= eta_cpu <= 1.5 * left_cpu, (eta_cpu, left_cpu, counted)
