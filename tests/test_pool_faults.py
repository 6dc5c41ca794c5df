"""A process-pool run that loses its parent or a worker (issue 21 items 2 and 3): workers end
with their parent and write nothing after it; a killed worker ends the run with one clear
error, and a resume completes the rows."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from studies import THREE_INPUTS

from jaxvib import store
from jaxvib.driver import run_study
from jaxvib.driver.executors import ExecutorError, InProcess, ProcessPool
from jaxvib.study import parse_study_text

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]


def _study_text(n_samples: int, chunk: int) -> str:
    head = f"""
[study]
design = "mc"
n_samples = {n_samples}
seed = 3
chunk_size = {chunk}
output_dir = "unused"
[outputs]
n_frequencies = 3
gradients = true
"""
    return head + THREE_INPUTS


def _children(pid: int) -> set[int]:
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.add(int(entry.name))
    return found


_PF_EXITING = 0x4  # linux/sched.h: set on a thread as it enters do_exit (no way back)


def _thread_files(pid: int, name: str) -> dict[int, str]:
    """The text of /proc/PID/task/TID/``name`` of each thread of ``pid`` still listed, by TID;
    {} when the process is gone (experiments/pool_parent_kill.py reads ``schedstat``)."""
    found = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return found
    for tid in tids:
        try:
            found[int(tid)] = Path(f"/proc/{pid}/task/{tid}/{name}").read_text()
        except OSError:
            continue  # the thread exited while listed
    return found


def _threads(pid: int) -> list[tuple[str, int]]:
    """(state, flags) of each thread of ``pid`` still listed; [] when the process is gone."""
    stats = (text.rsplit(")", 1)[1].split() for text in _thread_files(pid, "stat").values())
    return [(fields[0], int(fields[6])) for fields in stats]


def _alive(pid: int) -> bool:
    """Whether ``pid`` is not gone: a thread of it that is not a zombie is still listed. A
    group leader turns zombie while its other threads may still be exiting (one of them then
    frees the memory), so the leader's own state alone is not enough."""
    return any(state not in ("Z", "X") for state, _ in _threads(pid))


def _stopped(pid: int) -> bool:
    """Whether ``pid`` can run no more code of its own: every thread has entered the kernel's
    exit path (PF_EXITING) or is gone. What is left is the kernel freeing its memory."""
    return all(flags & _PF_EXITING or state in ("Z", "X") for state, flags in _threads(pid))


def start_pool_run(tmp_path, *, processes: int) -> tuple[subprocess.Popen, Path]:
    """`jaxvib run --executor pool` of a long study in a child process, once it has written
    its first part: (the process, its run directory)."""
    study_file = tmp_path / "study.toml"
    study_file.write_text(_study_text(64 * 400, 64))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "jaxvib", "run", str(study_file), "--out", str(out),
           "--executor", "pool", "--processes", str(processes), "--no-progress"]  # fmt: skip
    parent = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    while not store.part_files(out):
        if parent.poll() is not None or time.monotonic() > deadline:
            parent.kill()
            raise AssertionError(f"no part written: {parent.stderr.read().decode()}")
        time.sleep(0.05)
    return parent, out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_workers_end_with_their_parent(tmp_path):
    """Item 2: after kill -9 of a pool run, its workers lived on and wrote more parts, under
    the lock of the next run (a SIGTERM: tests/test_pool_parent.py)."""
    parent, out = start_pool_run(tmp_path, processes=1)
    try:
        workers = {pid for pid in _children(parent.pid) if not _tracker(pid)}
        assert workers
        parent.send_signal(signal.SIGKILL)
        t0, killed_ns = time.monotonic(), time.time_ns()
        while any(_alive(pid) for pid in workers) and time.monotonic() - t0 < 10:
            time.sleep(0.002)
        gone = time.monotonic() - t0
        parent.wait(timeout=30)
    finally:
        if parent.poll() is None:
            parent.kill()
        parent.stderr.close()
    # issue 28 G8: the kernel kills the workers with their parent (they lived 0.10-0.26 s on,
    # polling); 1 s only says "not a poll plus a chunk" (experiments/pool_parent_kill.py
    # measures it)
    assert gone < 1.0, f"a pool worker outlived its parent by {gone:.3f} s"
    time.sleep(0.5)
    # a rename sets the part's ctime from the kernel's coarse clock, never ahead of
    # time.time_ns(): a part committed after the kill (1 of 10 trials before) has a later one
    late = [p.name for p in store.part_files(out).values() if p.stat().st_ctime_ns > killed_ns]
    assert late == [], f"parts committed after the parent was killed: {late}"


def _tracker(pid: int) -> bool:
    """multiprocessing's resource tracker (a child of the parent, not a pool worker)."""
    try:
        return b"resource_tracker" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def test_a_killed_worker_ends_the_run_with_one_clear_error(tmp_path):
    """Item 3: a worker killed mid-run gave a raw BrokenProcessPool traceback."""
    study = parse_study_text(_study_text(64 * 12, 64), source="test_pool_faults.py")
    out = tmp_path / "run"

    def kill_worker(record, done, total):
        if done == record.rows:  # after the first part: kill the worker that wrote it
            os.kill(record.pid, signal.SIGKILL)

    pool = ProcessPool(1)
    try:
        with pytest.raises(ExecutorError, match="a pool worker process died") as err:
            run_study(study, out, executor=pool, progress=kill_worker)
        assert str(out) in str(err.value) and "run the study again" in str(err.value)
        assert store.part_files(out)
    finally:
        pool.close()
    local = InProcess()
    info = run_study(study, out, executor=local)
    assert info.complete and info.skipped >= 1
    again = tmp_path / "again"
    run_study(study, again, executor=local)
    pd.testing.assert_frame_equal(
        store.read_results(out), store.read_results(again), check_exact=True
    )
