"""kill -9 of a process-pool run's parent, repeated (issue 28 G8): how long its workers live on
and whether any part is committed after the kill.

    python experiments/pool_parent_kill.py [TRIALS] [WORKERS]

Then, as the baseline in the same run, as many trials that kill one worker itself with SIGKILL:
how long a killed worker takes to be gone at all (its memory unmapped) on this machine now.

Two times a trial, for the slowest worker: *stopped*, when every thread of every worker has
entered the kernel's exit path (PF_EXITING: no code of the worker's own can run again, so it
can write nothing), and *gone*, when every thread but a zombie group leader has exited (its
memory freed). Between the two the kernel unmaps the worker's memory; the last column splits
that teardown, from the exiting threads' schedstat, into CPU time and time spent waiting for
a CPU (on a loaded machine most of it is the wait).

Each trial starts ``jaxvib run --executor pool -j WORKERS`` on a three-input study, waits for
its first part, kills the parent with SIGKILL at a random moment 0-2 s later, then polls
/proc every 1 ms until no worker is alive (the parent's own end is timed too: its workers'
death signal is sent when the thread that spawned them has exited), and lists the parts
whose ctime (set by the rename that commits a part, from the kernel's coarse clock, never
ahead of ``time.time_ns()``) is later than the kill. Linux only. Prints one line a trial and
the worst case.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_pool_faults import (  # noqa: E402
    _alive,
    _children,
    _stopped,
    _study_text,
    _thread_files,
    _tracker,
)

from jaxvib import store  # noqa: E402


def trial(base: Path, workers: int, rng: random.Random, direct: bool = False):
    study_file = base / "study.toml"
    study_file.write_text(_study_text(64 * 2000, 64))
    out = base / "run"
    cmd = [sys.executable, "-m", "jaxvib", "run", str(study_file), "--out", str(out),
           "--executor", "pool", "-j", str(workers), "--no-progress"]  # fmt: skip
    log = (base / "stderr.txt").open("wb")
    parent = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log)
    while not store.part_files(out):
        if parent.poll() is not None:
            raise RuntimeError(f"the run ended with {parent.returncode} before a part")
        time.sleep(0.05)
    time.sleep(rng.uniform(0.0, 2.0))
    pids = {pid for pid in _children(parent.pid) if not _tracker(pid)}
    if parent.poll() is not None or not pids:  # not a kill of a running pool: say so
        parent.wait()
        tail = (base / "stderr.txt").read_text().strip().splitlines()[-1:]
        raise RuntimeError(f"the run ended ({parent.returncode}) before the kill: {tail}")
    if direct:  # the baseline: one worker killed itself
        pids = {min(pids)}
    first = {pid: _schedstat(pid) for pid in pids}
    if direct:
        os.kill(min(pids), signal.SIGKILL)
    else:
        parent.send_signal(signal.SIGKILL)
    t0, killed_ns = time.monotonic(), time.time_ns()
    parent_gone = stopped = None
    split = {}
    while any(_alive(pid) for pid in pids) and time.monotonic() - t0 < 30:
        now = time.monotonic() - t0
        if parent_gone is None and not _alive(parent.pid):
            parent_gone = now
        if stopped is None and all(_stopped(pid) for pid in pids):
            stopped = now
        for pid in pids:  # each thread's last sample before it exits
            split.setdefault(pid, {}).update(_schedstat(pid))
        time.sleep(0.001)
    gone = time.monotonic() - t0
    parent_gone = gone if parent_gone is None else parent_gone
    stopped = gone if stopped is None else stopped
    if direct:
        parent.kill()
    parent.wait()
    time.sleep(1.0)
    late = [p.name for p in store.part_files(out).values() if p.stat().st_ctime_ns > killed_ns]
    return parent_gone, stopped, gone, late, _teardown(first, split)


def _schedstat(pid: int) -> dict[int, tuple[int, int]]:
    """(ns on a CPU, ns waiting for one) of each thread of ``pid`` still listed."""
    fields = {tid: text.split() for tid, text in _thread_files(pid, "schedstat").items()}
    return {tid: (int(f[0]), int(f[1])) for tid, f in fields.items()}


def _teardown(first: dict, last: dict) -> str:
    """The CPU and wait ms of the slowest worker's threads, summed, from the kill to each
    thread's last sample."""
    run = wait = 0
    for pid, threads in last.items():
        before = first.get(pid, {})
        pairs = [(t, before[tid]) for tid, t in threads.items() if tid in before]
        r = sum(t[0] - b[0] for t, b in pairs)
        if r >= run:
            run, wait = r, sum(t[1] - b[1] for t, b in pairs)
    return f"{run / 1e6:.1f} ms on a CPU, {wait / 1e6:.1f} ms waiting for one"


def main() -> None:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    workers = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    rng = random.Random(2026)
    worst_stopped = worst_gone = 0.0
    late_total = 0
    for i in range(trials):
        with tempfile.TemporaryDirectory() as tmp:
            parent_gone, stopped, gone, late, teardown = trial(Path(tmp), workers, rng)
        worst_stopped, worst_gone = max(worst_stopped, stopped), max(worst_gone, gone)
        late_total += len(late)
        print(f"trial {i + 1}: parent gone {parent_gone * 1e3:.1f} ms; workers stopped "
              f"{stopped * 1e3:.1f} ms, gone {gone * 1e3:.1f} ms after kill -9 (teardown "
              f"{teardown}); parts committed after it: {late or 'none'}", flush=True)  # fmt: skip
    print(f"{trials} trials, {workers} workers: worst stopped {worst_stopped * 1e3:.1f} ms, "
          f"worst gone {worst_gone * 1e3:.1f} ms; late parts: {late_total}")  # fmt: skip
    for i in range(trials):
        with tempfile.TemporaryDirectory() as tmp:
            _, stopped, gone, _, teardown = trial(Path(tmp), workers, rng, direct=True)
        print(f"baseline {i + 1}, one worker killed itself: stopped {stopped * 1e3:.1f} ms, "
              f"gone {gone * 1e3:.1f} ms (teardown {teardown})", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
