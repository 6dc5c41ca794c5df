"""kill -9 of a process-pool run's parent, repeated (issue 28 G8): how long its workers live on
and whether any part is committed after the kill.

    python experiments/pool_parent_kill.py [TRIALS] [WORKERS]

Then, as the baseline in the same run, as many trials that kill one worker itself with SIGKILL:
how long a killed worker takes to be gone at all (its memory unmapped) on this machine now.

Each trial starts ``jaxvib run --executor pool -j WORKERS`` on a three-input study, waits for
its first part, kills the parent with SIGKILL at a random moment 0-2 s later, then polls
/proc every 1 ms until no worker is alive (a zombie counts as gone; the parent's own end is
timed too: its workers' death signal is sent when it has exited), and lists the parts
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

from test_pool_faults import _alive, _children, _study_text, _tracker  # noqa: E402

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
        os.kill(min(pids), signal.SIGKILL)
    else:
        parent.send_signal(signal.SIGKILL)
    t0, killed_ns = time.monotonic(), time.time_ns()
    parent_gone = None
    while any(_alive(pid) for pid in pids) and time.monotonic() - t0 < 30:
        if parent_gone is None and not _alive(parent.pid):
            parent_gone = time.monotonic() - t0
        time.sleep(0.001)
    gone = time.monotonic() - t0
    parent_gone = gone if parent_gone is None else parent_gone
    if direct:
        parent.kill()
    parent.wait()
    time.sleep(1.0)
    late = [p.name for p in store.part_files(out).values() if p.stat().st_ctime_ns > killed_ns]
    return parent_gone, gone, late


def main() -> None:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    workers = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    rng = random.Random(2026)
    worst, late_total = 0.0, 0
    for i in range(trials):
        with tempfile.TemporaryDirectory() as tmp:
            parent_gone, gone, late = trial(Path(tmp), workers, rng)
        worst, late_total = max(worst, gone), late_total + len(late)
        print(f"trial {i + 1}: parent gone {parent_gone * 1e3:.1f} ms, workers gone "
              f"{gone * 1e3:.1f} ms after kill -9; parts committed after it: "
              f"{late or 'none'}", flush=True)  # fmt: skip
    print(f"{trials} trials, {workers} workers: worst {worst * 1e3:.1f} ms; late: {late_total}")
    times = []
    for _ in range(trials):
        with tempfile.TemporaryDirectory() as tmp:
            times.append(trial(Path(tmp), workers, rng, direct=True)[1])
    print("baseline, one worker killed itself: gone after "
          + ", ".join(f"{t * 1e3:.1f}" for t in times) + " ms", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
