"""The one run driver: plan -> for each missing chunk: sample -> evaluate -> write -> finalize.

``run_study(study, out_dir, executor=...)`` opens the directory (checks first, then the
writer lock, then the resume scan: :func:`jaxvib.store.open_run`), hands the missing chunks
to an executor (in-process, a local process pool, or Dask; see :mod:`jaxvib.driver.executors`),
keeps the manifest as parts land, calls ``progress(record, rows_done, rows_todo)`` after
each chunk (a :class:`~jaxvib.store.ChunkRecord`), ends with the manifest rebuilt from the
parts on disk and returns a :class:`RunResult`. Rows are a pure
function of the study and the global sample id, so they do not depend on the executor, the
chunk size, the worker count or the order chunks finish in.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING

from jaxvib import store
from jaxvib.driver.executors import Executor, check_options, choose
from jaxvib.driver.spec import run_spec
from jaxvib.jaxsetup import configure
from jaxvib.store import ChunkRecord

if TYPE_CHECKING:
    from jaxvib.driver.dask import ClusterUse


@dataclass(frozen=True)
class RunResult:
    """What one :func:`run_study` did.

    ``computed``: chunks this run handed to its executor (``rows`` rows, ``failed`` of them
    failed: status neither ``ok`` nor ``mixed``, whose MLRF is a number); ``skipped``: chunks
    whose valid part was there already (a resumed run);
    ``problems``: parts found damaged and set aside; ``removed``: dead temporaries deleted;
    ``complete``: every chunk of the study has a valid part now; ``seconds`` wall time and
    ``cpu_seconds`` of this process and its waited-for children; ``executor``: where the
    chunks ran, which compiled ``compilations`` evaluators; ``cluster`` and
    ``chunks_by_worker``: the Dask cluster and the chunks each of its workers wrote (None and
    empty elsewhere).
    """

    out_dir: Path
    n_chunks: int
    computed: int
    skipped: int
    rows: int
    failed: int
    problems: tuple[str, ...]
    removed: tuple[str, ...]
    notes: tuple[str, ...]
    complete: bool
    seconds: float
    cpu_seconds: float
    executor: str
    compilations: int
    cluster: ClusterUse | None = None
    chunks_by_worker: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "chunks_by_worker", MappingProxyType(dict(self.chunks_by_worker)))

    @property
    def resumed(self) -> bool:
        """Whether the run kept parts an earlier run had written."""
        return self.skipped > 0

    @property
    def samples_per_s(self) -> float | None:
        return self.rows / self.seconds if self.rows and self.seconds > 0 else None

    @property
    def cores_used(self) -> float | None:
        """CPU seconds per wall second: how many cores the run kept busy."""
        return self.cpu_seconds / self.seconds if self.seconds > 0 else None

    def to_dict(self) -> dict:
        """The record as plain JSON values (``jaxvib run --json`` prints it as ``run``)."""
        out = {
            "out_dir": str(self.out_dir),
            "n_chunks": self.n_chunks,
            "computed": self.computed,
            "skipped": self.skipped,
            "rows": self.rows,
            "failed": self.failed,
            "problems": list(self.problems),
            "removed": list(self.removed),
            "notes": list(self.notes),
            "complete": self.complete,
            "seconds": self.seconds,
            "cpu_seconds": self.cpu_seconds,
            "samples_per_s": self.samples_per_s,
            "cores_used": self.cores_used,
            "executor": self.executor,
            "compilations": self.compilations,
        }
        if self.cluster is not None:
            out.update(
                scheduler=self.cluster.scheduler,
                workers=self.cluster.workers,
                tasks=self.cluster.tasks,
                chunks_by_worker=dict(self.chunks_by_worker),
            )
        return out


def _cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


@dataclass
class _Landed:
    """The chunks an executor reported so far (each recorded in the manifest's journal as it
    lands, :meth:`jaxvib.store.Prepared.land`)."""

    digests: dict[int, str]
    rows: int = 0
    failed: int = 0
    by_worker: dict[str, int] = field(default_factory=dict)


def _land(records, prepared: store.Prepared, progress, todo: int) -> _Landed:
    """Record each chunk's part as the executor reports it (written, or checked, under this
    run's lock)."""
    landed = _Landed(prepared.digests)
    for record in records:
        prepared.land(record.chunk, record.rows, record.sha256)
        landed.failed += record.failed
        landed.rows += record.rows
        if record.worker is not None:
            landed.by_worker[record.worker] = landed.by_worker.get(record.worker, 0) + 1
        if progress is not None:
            progress(record, landed.rows, todo)
    return landed


def run_study(
    study,
    out_dir: Path | str | None = None,
    *,
    executor: str | Executor = "auto",
    progress: Callable[[ChunkRecord, int, int], None] | None = None,
    wait: bool = False,
    lock_timeout: float | None = None,
    evaluator=None,
    processes: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    connect_timeout: float | None = None,
    warn: Callable[[str], None] | None = None,
    inform: Callable[[str], None] | None = None,
) -> RunResult:
    """Run (or resume, or grow) ``study`` into ``out_dir`` (default ``study.output_dir``).

    ``executor``: "auto" (default: in-process, each batch split over one CPU device per
    core; a process pool for >= POOL_MIN_SAMPLES samples on >= 2 cores where this process
    has a single device), "inprocess", "pool", "dask", or an :class:`Executor` (kept open
    for the caller). ``workers``/``scheduler`` choose Dask. ``wait`` waits for another run's
    lock instead of refusing. Returns what the run did (:class:`RunResult`).
    """
    owned = isinstance(executor, str)
    if owned:  # every option checked before the directory is opened (and so written)
        check_options(
            executor, processes=processes, workers=workers, scheduler=scheduler,
            connect_timeout=connect_timeout,
        )  # fmt: skip
    configure()  # float64 before any array: see jaxvib.jaxsetup
    out_dir = Path(out_dir if out_dir is not None else study.output_dir)
    warn = warn or (lambda line: sys.stderr.write(f"warning: {line}\n"))
    inform = inform or (lambda line: sys.stderr.write(f"note: {line}\n"))
    t0, cpu0 = time.perf_counter(), _cpu_seconds()
    runner = None
    if owned and (executor == "dask" or workers is not None or scheduler is not None):
        runner = choose(
            executor, workers=workers, scheduler=scheduler, connect_timeout=connect_timeout
        )
    prepared = _open(study, out_dir, runner, wait=wait, timeout=lock_timeout)
    skipped = len(prepared.done)  # found done: each chunk that lands is added to ``done``
    try:
        for line in prepared.notes:
            inform(line)
        for line in prepared.problems:
            warn(line)
        runner, landed = _compute(
            study, out_dir, prepared, executor, runner, progress,
            processes=processes, evaluator=evaluator,
        )  # fmt: skip
        manifest = store.finalize(prepared, landed.digests)
    finally:
        prepared.close()
    _check_complete(out_dir, prepared, manifest)
    return RunResult(
        out_dir=out_dir,
        n_chunks=len(prepared.plan),
        computed=len(prepared.missing),
        skipped=skipped,
        rows=landed.rows,
        failed=landed.failed,
        problems=tuple(prepared.problems),
        removed=tuple(prepared.removed),
        notes=tuple(prepared.notes),
        complete=manifest["complete"],
        seconds=time.perf_counter() - t0,
        cpu_seconds=_cpu_seconds() - cpu0,
        executor=runner.describe(),
        compilations=runner.compilations,
        cluster=runner.cluster(),
        chunks_by_worker=landed.by_worker,
    )


def _open(study, out_dir: Path, runner, *, wait: bool, timeout: float | None) -> store.Prepared:
    """The run directory opened for writing (:func:`jaxvib.store.open_run`); a runner made
    for this run is closed when that fails."""
    try:
        spec = run_spec(study, out_dir)
        return store.open_run(spec, out_dir, wait=wait, timeout=timeout)
    except BaseException:
        if runner is not None:
            runner.close()
        raise


def _compute(study, out_dir, prepared, executor, runner, progress, *, processes, evaluator):
    """The missing chunks handed to the runner (chosen now for their number unless one was
    made already or given), their records landed; a runner this run owns is closed after.
    Returns (runner, :class:`_Landed`)."""
    owned = isinstance(executor, str)
    todo = sum(hi - lo for _, lo, hi in prepared.missing)
    if runner is None:
        runner = (
            executor
            if not owned
            else choose(executor, n_todo=todo, processes=processes, evaluator=evaluator)
        )
    records = runner.run(study, out_dir, prepared.missing)
    try:
        landed = _land(records, prepared, progress, todo)
    finally:
        if hasattr(records, "close"):
            records.close()  # an executor's run ends before its lock is let go
        if owned:
            runner.close()
    return runner, landed


def _check_complete(out_dir: Path, prepared, manifest) -> None:
    """A StoreError where chunks this run computed have no valid part after every task."""
    if prepared.missing and not manifest["complete"]:
        lost = sorted({c for c, _, _ in prepared.plan} - {int(c) for c in manifest["chunks_done"]})
        raise store.StoreError(
            f"{out_dir}: chunks {lost[:10]} have no valid part after every task finished; "
            "run again to compute them"
        )
