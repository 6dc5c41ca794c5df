"""The study engine: chunks of samples through one compiled ``jit(vmap(evaluate_one))``.

A study of N samples is cut into chunks of ``study.chunk_size`` (the last one shorter). Each
chunk's inputs come from :func:`jaxvib.sampling.sample_inputs` by GLOBAL sample id, so rows do
not depend on chunk size or order. Evaluation runs one JAX computation at a time in the calling
thread; in :func:`run_study` a single background thread writes the previous chunk's Parquet
part while the next chunk computes (a queue of one chunk keeps memory bounded by the chunk
size, not by N).

Pieces for other drivers (a Dask worker runs :func:`run_chunk`)::

    evaluator = BatchEvaluator(study)
    prepared = prepare_output(study, out_dir)      # refuse another study, clean, find work
    for chunk, start, stop in prepared.missing:
        run_chunk(study, chunk, out_dir, evaluator=evaluator)
    finalize(study, out_dir)                        # manifest from the parts on disk
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from jaxvib import store
from jaxvib.evaluate.batch import BatchEvaluator
from jaxvib.store.status import STATUS_NAMES, Status


def plan_chunks(study) -> list[tuple[int, int, int]]:
    """(chunk id, start, stop) for every chunk of the study; the last may be shorter."""
    n, size = int(study.n_samples), int(study.chunk_size)
    return [(c, lo, min(lo + size, n)) for c, lo in enumerate(range(0, n, size))]


def result_columns(study) -> list[str]:
    """The Parquet columns of a study's rows, in order."""
    cols = ["sample_id", *study.varied_names, "mlrf_hz", "mlrf_mode", "mlrf_label"]
    cols += [f"f{j + 1}_hz" for j in range(study.n_frequencies)]
    if study.gradients:
        cols += [f"grad_{n}" for n in study.varied_names]
    return [*cols, "status"]


def rows_table(study, start: int, inputs: Mapping, outputs: Mapping) -> pa.Table:
    """One chunk's rows as an Arrow table (columns :func:`result_columns`)."""
    n = len(outputs["mlrf_hz"])
    cols: dict[str, pa.Array] = {"sample_id": pa.array(np.arange(start, start + n, dtype=np.int64))}
    for name in study.varied_names:
        cols[name] = pa.array(np.asarray(inputs[name], dtype=np.float64))
    cols["mlrf_hz"] = pa.array(outputs["mlrf_hz"])
    cols["mlrf_mode"] = pa.array(outputs["mlrf_mode"].astype(np.int32))
    cols["mlrf_label"] = pa.array(outputs["mlrf_label"], type=pa.string()).dictionary_encode()
    freqs = outputs["frequencies_hz"]
    for j in range(study.n_frequencies):
        cols[f"f{j + 1}_hz"] = pa.array(freqs[:, j])
    if study.gradients:
        for name in study.varied_names:
            cols[f"grad_{name}"] = pa.array(outputs[f"grad_{name}"])
    names = np.array([STATUS_NAMES[int(s)] for s in range(len(STATUS_NAMES))], dtype=object)
    cols["status"] = pa.array(names[outputs["status"].astype(np.int64)], type=pa.string())
    cols["status"] = cols["status"].dictionary_encode()
    return pa.table(cols)


def compute_chunk(study, chunk: int, start: int, stop: int, evaluator: BatchEvaluator):
    """(table, n_failed) of one chunk: sample by global id, evaluate, build the rows."""
    from jaxvib.sampling import sample_inputs

    inputs = sample_inputs(study, start, stop)
    outputs = evaluator(inputs)
    failed = int(np.count_nonzero(outputs["status"] != Status.OK))
    return rows_table(study, start, inputs, outputs), failed


@dataclass(frozen=True)
class Prepared:
    """State of an output directory before a run: what is done, what to compute, what was fixed."""

    out_dir: Path
    done: dict[int, int]  # chunk -> rows of each valid part
    missing: list[tuple[int, int, int]]  # (chunk, start, stop) still to compute
    problems: list[str] = field(default_factory=list)  # corrupt parts found (set aside)
    removed: list[str] = field(default_factory=list)  # leftover temporaries deleted
    created: str | None = None


def _scan(study, out_dir: Path, plan) -> tuple[dict[int, int], list, list[str]]:
    """Check every part on disk: valid ones count as done, bad ones are set aside."""
    columns = result_columns(study)
    bounds = {c: (lo, hi) for c, lo, hi in plan}
    done, problems = {}, []
    for chunk, path in store.part_files(out_dir).items():
        if chunk not in bounds:
            aside = store.set_aside(path)
            problems.append(
                f"{path.name}: chunk {chunk} is not in this study (set aside as {aside.name})"
            )
            continue
        lo, hi = bounds[chunk]
        problem = store.check_part(path, study, chunk, lo, hi, columns)
        if problem is None:
            done[chunk] = hi - lo
        else:
            aside = store.set_aside(path)
            problems.append(f"{path.name}: {problem}; set aside as {aside.name}, recomputing")
    missing = [(c, lo, hi) for c, lo, hi in plan if c not in done]
    return done, missing, problems


def prepare_output(study, out_dir: Path) -> Prepared:
    """Open ``out_dir`` for ``study`` (refuse another study), remove leftover temporaries,
    set aside corrupt parts, and list the chunks still to compute."""
    out_dir = Path(out_dir)
    plan = plan_chunks(study)
    manifest = store.open_directory(study, out_dir, n_chunks=len(plan))
    removed = store.remove_temporaries(out_dir)
    done, missing, problems = _scan(study, out_dir, plan)
    return Prepared(out_dir, done, missing, problems, removed, manifest.get("created"))


def missing_chunks(study, out_dir: Path) -> list[tuple[int, int, int]]:
    """(chunk, start, stop) of every chunk without a valid part in ``out_dir``."""
    return prepare_output(study, out_dir).missing


def run_chunk(study, chunk: int, out_dir: Path, *, evaluator: BatchEvaluator) -> dict:
    """Compute and write one chunk's part; a valid existing part is kept (idempotent).

    Returns ``{"chunk", "start", "stop", "rows", "failed", "skipped", "seconds", "path"}``.
    """
    out_dir = Path(out_dir)
    plan = plan_chunks(study)
    if not 0 <= chunk < len(plan):
        raise ValueError(f"chunk {chunk} is not in 0..{len(plan) - 1}")
    _, start, stop = plan[chunk]
    path = out_dir / store.part_name(chunk)
    t0 = time.perf_counter()
    record = {"chunk": chunk, "start": start, "stop": stop, "rows": stop - start, "path": str(path)}
    if path.exists():
        problem = store.check_part(path, study, chunk, start, stop, result_columns(study))
        if problem is None:
            failed = store.count_failed(path)
            return {
                **record,
                "failed": failed,
                "skipped": True,
                "seconds": time.perf_counter() - t0,
            }
        store.set_aside(path)
    table, failed = compute_chunk(study, chunk, start, stop, evaluator)
    store.write_part(out_dir, chunk, table, store.part_metadata(study, chunk, start, stop))
    return {**record, "failed": failed, "skipped": False, "seconds": time.perf_counter() - t0}


def finalize(study, out_dir: Path) -> dict:
    """Write the manifest from the valid parts on disk (after any driver); return it."""
    out_dir = Path(out_dir)
    plan = plan_chunks(study)
    manifest = store.open_directory(study, out_dir, n_chunks=len(plan))
    done = {}
    for chunk, lo, hi in plan:
        path = out_dir / store.part_name(chunk)
        if path.exists() and store.part_is_whole(path, study, chunk, lo, hi):
            done[chunk] = hi - lo
    return store.write_manifest(
        out_dir, study, done, n_chunks=len(plan), created=manifest.get("created")
    )


class Progress:
    """A one-line progress report on stderr: samples done, samples/s, ETA (and a note).

    The rate leaves out the first update (the first chunk pays the compile). The distributed
    driver passes a ``note`` such as "2 worker(s)".
    """

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.done = total, enabled, 0
        self.t0 = time.perf_counter()
        self.first: tuple[int, float] | None = None  # after the first chunk (it compiles)

    def update(self, n: int, note: str = "") -> None:
        self.done += n
        now = time.perf_counter()
        if self.first is None:
            self.first = (self.done, now)
        if not self.enabled:
            return
        done0, t1 = self.first
        if self.done > done0 and now > t1:
            rate = (self.done - done0) / (now - t1)
        else:
            rate = self.done / (now - self.t0) if now > self.t0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        width = 30
        filled = int(width * self.done / self.total) if self.total else width
        sys.stderr.write(
            f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} samples  "
            f"{rate:8.0f} samples/s  ETA {eta:6.0f} s" + (f"  {note}" if note else "")
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


class _Writer(threading.Thread):
    """Writes finished chunks' parts (pyarrow I/O only, no JAX) and keeps the manifest."""

    def __init__(self, study, prepared: Prepared, n_chunks: int):
        super().__init__(daemon=True, name="jaxvib-writer")
        self.study, self.prepared, self.n_chunks = study, prepared, n_chunks
        self.queue: queue.Queue = queue.Queue(maxsize=1)
        self.done = dict(prepared.done)
        self.error: BaseException | None = None

    def run(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            if self.error is not None:
                continue
            chunk, start, stop, table = item
            try:
                meta = store.part_metadata(self.study, chunk, start, stop)
                store.write_part(self.prepared.out_dir, chunk, table, meta)
                self.done[chunk] = stop - start
                store.write_manifest(
                    self.prepared.out_dir,
                    self.study,
                    self.done,
                    n_chunks=self.n_chunks,
                    created=self.prepared.created,
                )
            except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
                self.error = exc

    def put(self, item) -> None:
        while True:
            if self.error is not None:
                raise self.error
            try:
                self.queue.put(item, timeout=0.5)
                return
            except queue.Full:
                continue


def run_summary(
    out_dir, plan, prepared: Prepared, manifest: dict, *, failed: int, seconds: float, **extra
) -> dict:
    """The summary record a run returns (in-process or distributed); ``extra`` is appended."""
    todo = sum(hi - lo for _, lo, hi in prepared.missing)
    return {
        "out_dir": str(out_dir),
        "n_chunks": len(plan),
        "computed": len(prepared.missing),
        "skipped": len(prepared.done),
        "failed": failed,
        "problems": list(prepared.problems),
        "removed": list(prepared.removed),
        "complete": manifest["complete"],
        "seconds": seconds,
        "samples_per_s": todo / seconds if todo and seconds > 0 else None,
        **extra,
    }


def run_study(study, out_dir: Path | None = None, *, progress: bool = True, evaluator=None) -> dict:
    """Run (or resume) ``study`` into ``out_dir`` (default ``study.output_dir``).

    Returns ``{"out_dir", "n_chunks", "computed", "skipped", "failed", "problems", "removed",
    "seconds", "samples_per_s", "compilations"}``; ``failed`` counts the newly computed
    samples whose status is not ok (see :mod:`jaxvib.summary` for the whole directory).
    """
    out_dir = Path(out_dir if out_dir is not None else study.output_dir)
    t0 = time.perf_counter()
    prepared = prepare_output(study, out_dir)
    plan = plan_chunks(study)
    for line in prepared.problems:
        sys.stderr.write(f"warning: {line}\n")
    todo = sum(hi - lo for _, lo, hi in prepared.missing)
    failed = 0
    if prepared.missing:
        evaluator = evaluator or BatchEvaluator(study)
        writer = _Writer(study, prepared, len(plan))
        writer.start()
        bar = Progress(todo, progress)
        try:
            for chunk, start, stop in prepared.missing:
                table, n_failed = compute_chunk(study, chunk, start, stop, evaluator)
                failed += n_failed
                writer.put((chunk, start, stop, table))
                bar.update(stop - start)
        finally:
            writer.queue.put(None)
            writer.join()
            bar.close()
        if writer.error is not None:
            raise writer.error
    manifest = finalize(study, out_dir)
    return run_summary(
        out_dir,
        plan,
        prepared,
        manifest,
        failed=failed,
        seconds=time.perf_counter() - t0,
        compilations=evaluator.compilations if evaluator is not None else 0,
    )
