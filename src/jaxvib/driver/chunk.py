"""One chunk's work, the same in every executor: sample by global id, evaluate, build rows."""

from __future__ import annotations

import os
import time
from pathlib import Path

from jaxvib import store
from jaxvib.store.schema import count_not_ok, rows_table


class ExecutorError(ValueError):
    """An executor that cannot be used as asked, or that lost a worker; the message says
    why."""


def cpu_cores() -> int:
    """CPU cores this process may run on (its affinity mask; all cores where unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - platforms without affinity masks
        return os.cpu_count() or 1


def local_devices() -> int:
    """JAX devices this process computes on (one CPU device per core unless told otherwise:
    see :mod:`jaxvib.jaxsetup`)."""
    import jax

    return jax.local_device_count()


def sample(study, start: int, stop: int) -> dict:
    """The study's inputs for global sample ids ``start..stop-1``."""
    if hasattr(study, "sample_inputs"):
        return study.sample_inputs(start, stop)
    from jaxvib.sampling import sample_inputs  # until the study owner adds Study.sample_inputs

    return sample_inputs(study, start, stop)


def compute_chunk(study, start: int, stop: int, evaluator):
    """(Arrow table, samples not ok) of the rows ``start..stop-1``."""
    return finish_chunk(study, start_chunk(study, start, stop, evaluator), evaluator)


def start_chunk(study, start: int, stop: int, evaluator):
    """Sample rows ``start..stop-1`` and start their evaluation on the devices (a
    :class:`~jaxvib.evaluate.BatchEvaluator`'s ``submit``); :func:`finish_chunk` ends it."""
    inputs = sample(study, start, stop)
    return start, inputs, evaluator.submit(inputs)


def finish_chunk(study, started, evaluator):
    """(Arrow table, samples not ok) of a :func:`start_chunk`."""
    start, inputs, handle = started
    outputs = evaluator.finish(handle)
    return rows_table(study, start, inputs, outputs), count_not_ok(outputs)


def run_chunk(study, chunk: int, start: int, stop: int, out_dir: Path, evaluator) -> dict:
    """Compute and write one chunk's part (keeps a valid existing part: idempotent); the
    record carries the part's content digest (``sha256``) for the manifest."""
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    record = {"chunk": chunk, "start": start, "stop": stop, "rows": stop - start}
    path = out_dir / store.part_name(chunk)
    if path.exists() and store.part_is_whole(path, study, chunk, start, stop):
        cols = store.result_columns(study)
        if store.check_part(path, study, chunk, start, stop, cols) is None:
            failed, digest = store.count_failed(path), store.part_digest(path)
            record.update(failed=failed, skipped=True, seconds=0.0, sha256=digest)
            return {**record, "pid": os.getpid()}
    table, failed = compute_chunk(study, start, stop, evaluator)
    meta = store.part_metadata(study, chunk, start, stop)
    digest = store.write_part(out_dir, chunk, table, meta)
    seconds = time.perf_counter() - t0
    record.update(failed=failed, skipped=False, seconds=seconds, sha256=digest)
    return {**record, "pid": os.getpid()}
