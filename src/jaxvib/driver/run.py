"""The one run driver: plan -> for each missing chunk: sample -> evaluate -> write -> finalize.

``run_study(study, out_dir, executor=...)`` opens the directory (checks first, then the
writer lock, then the resume scan: :func:`jaxvib.store.open_run`), hands the missing chunks
to an executor (in-process, a local process pool, or Dask; see :mod:`jaxvib.driver.executors`),
keeps the manifest as parts land, calls ``progress(record, rows_done, rows_todo)`` after
each chunk, and ends with the manifest rebuilt from the parts on disk. Rows are a pure
function of the study and the global sample id, so they do not depend on the executor, the
chunk size, the worker count or the order chunks finish in.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

from jaxvib import store
from jaxvib.driver.executors import choose
from jaxvib.jaxsetup import configure


def _cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def run_study(
    study,
    out_dir: Path | str | None = None,
    *,
    executor="auto",
    progress: Callable[[dict, int, int], None] | None = None,
    wait: bool = False,
    lock_timeout: float | None = None,
    evaluator=None,
    processes: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    connect_timeout: float | None = None,
    warn: Callable[[str], None] | None = None,
    inform: Callable[[str], None] | None = None,
) -> dict:
    """Run (or resume, or grow) ``study`` into ``out_dir`` (default ``study.output_dir``).

    ``executor``: "auto" (default: in-process, each batch split over one CPU device per
    core; a process pool for >= POOL_MIN_SAMPLES samples on >= 2 cores where this process
    has a single device), "inprocess", "pool", "dask", or an executor object (kept open
    for the caller). ``workers``/``scheduler`` choose Dask. ``wait`` waits for another run's
    lock instead of refusing. Returns the run record: ``out_dir, n_chunks, computed,
    skipped, failed, problems, removed, notes, complete, seconds, samples_per_s,
    cores_used, executor, compilations`` (+ Dask's ``scheduler, workers, tasks``).
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    out_dir = Path(out_dir if out_dir is not None else study.output_dir)
    warn = warn or (lambda line: sys.stderr.write(f"warning: {line}\n"))
    inform = inform or (lambda line: sys.stderr.write(f"note: {line}\n"))
    t0, cpu0 = time.perf_counter(), _cpu_seconds()
    owned = isinstance(executor, str)
    runner = None
    if owned and (executor == "dask" or workers is not None or scheduler is not None):
        runner = choose(
            executor, workers=workers, scheduler=scheduler, connect_timeout=connect_timeout
        )
    try:
        prepared = store.open_run(study, out_dir, wait=wait, timeout=lock_timeout)
    except BaseException:
        if runner is not None:
            runner.close()
        raise
    try:
        for line in prepared.notes:
            inform(line)
        for line in prepared.problems:
            warn(line)
        todo = sum(hi - lo for _, lo, hi in prepared.missing)
        if runner is None:
            runner = (
                executor
                if not owned
                else choose(executor, n_todo=todo, processes=processes, evaluator=evaluator)
            )
        done, digests, failed, rows = dict(prepared.done), dict(prepared.digests), 0, 0
        try:
            for record in runner.run(study, out_dir, prepared.missing):
                done[record["chunk"]] = record["rows"]
                digests[record["chunk"]] = record["sha256"]
                failed += record["failed"]
                rows += record["rows"]
                prepared.record(study, done, digests)
                if progress is not None:
                    progress(record, rows, todo)
        finally:
            alive = runner.alive_pids()
            if owned:
                runner.close()
                alive = set()
        manifest = store.finalize(study, prepared, alive, digests)
    finally:
        prepared.close()
    seconds = time.perf_counter() - t0
    info = {
        "out_dir": str(out_dir),
        "n_chunks": len(prepared.plan),
        "computed": len(prepared.missing),
        "skipped": len(prepared.done),
        "failed": failed,
        "problems": list(prepared.problems),
        "removed": list(prepared.removed),
        "notes": list(prepared.notes),
        "complete": manifest["complete"],
        "seconds": seconds,
        "samples_per_s": todo / seconds if todo and seconds > 0 else None,
        "cores_used": (_cpu_seconds() - cpu0) / seconds if seconds > 0 else None,
        "executor": runner.describe(),
        "compilations": getattr(runner, "compilations", 0),
    }
    if getattr(runner, "name", "") == "dask":
        info.update(
            scheduler=runner.address,
            workers=runner.workers,
            tasks=runner.tasks,
            chunks_by_worker=dict(runner.by_worker),
        )
    if prepared.missing and not manifest["complete"]:
        lost = sorted({c for c, _, _ in prepared.plan} - {int(c) for c in manifest["chunks_done"]})
        raise store.StoreError(
            f"{out_dir}: chunks {lost[:10]} have no valid part after every task finished; "
            "run again to compute them"
        )
    return info
