"""One chunk's work, the same in every executor: sample by global id, evaluate, build rows,
and hand them to the store, which writes the part and its :class:`~jaxvib.store.ChunkRecord`."""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa

from jaxvib import store
from jaxvib.driver.spec import part_spec
from jaxvib.jaxsetup import configure
from jaxvib.store import ChunkRecord, PartSpec
from jaxvib.store.schema import count_failed_rows, rows_table
from jaxvib.study import Study, parse_study_text

if TYPE_CHECKING:
    from jaxvib.evaluate import BatchEvaluator


class ExecutorError(ValueError):
    """An executor that cannot be used as asked, or that lost a worker; the message says
    why."""


@dataclass(frozen=True)
class ChunkJob:
    """What computing a study's chunks needs in one process: the study (its samples), what
    each part carries (``spec``) and the study's compiled evaluator (a
    :class:`~jaxvib.evaluate.BatchEvaluator`)."""

    study: Study
    spec: PartSpec
    evaluator: BatchEvaluator


# studies a worker process keeps compiled (a Dask worker may serve several clients' studies)
WORKER_STUDIES = 4
_WORKER_JOBS: OrderedDict[tuple[str, str], ChunkJob] = OrderedDict()


def chunk_job(study: Study, evaluator: BatchEvaluator | None = None) -> ChunkJob:
    """The :class:`ChunkJob` of ``study``, compiling its evaluator unless one is given."""
    if evaluator is None:
        from jaxvib.evaluate import BatchEvaluator  # JAX: loaded only where a chunk is computed

        evaluator = BatchEvaluator(study)
    return ChunkJob(study, part_spec(study), evaluator)


def worker_job(study_text: str, study_hash: str, where: str) -> ChunkJob:
    """A worker process's :class:`ChunkJob` of the study its client sent as canonical TOML,
    built on first use and then reused; refuses a study whose hash here differs from the
    client's (``where`` names this worker in the message)."""
    key = (study_text, study_hash)
    if key not in _WORKER_JOBS:
        configure()  # float64 and the compile cache, as in the client
        study = parse_study_text(study_text, source=f"<study sent to {where}>")
        if study.content_hash() != study_hash:
            raise ExecutorError(
                f"{where} computes study hash {study.content_hash()[:12]}, the client "
                f"{study_hash[:12]}: its packages (jaxvib, scipy) differ from the client's"
            )
        _WORKER_JOBS[key] = chunk_job(study)
        while len(_WORKER_JOBS) > WORKER_STUDIES:
            _WORKER_JOBS.popitem(last=False)
    _WORKER_JOBS.move_to_end(key)
    return _WORKER_JOBS[key]


def start_chunk(job: ChunkJob, start: int, stop: int):
    """Sample rows ``start..stop-1`` and start their evaluation on the devices (the
    evaluator's ``submit``); :func:`finish_chunk` ends it."""
    inputs = job.study.sample_inputs(start, stop)
    return start, inputs, job.evaluator.submit(inputs)


def finish_chunk(job: ChunkJob, started) -> tuple[pa.Table, int]:
    """(Arrow table, rows failed) of a :func:`start_chunk`."""
    start, inputs, handle = started
    rows = job.evaluator.finish(handle)
    gradient = rows.gradient_of(job.spec.inputs) if job.spec.gradients else None
    return rows_table(job.spec, start, inputs, rows, gradient), count_failed_rows(rows)


def run_chunk(
    job: ChunkJob, chunk: int, start: int, stop: int, out_dir: Path, *, guard=None
) -> ChunkRecord:
    """Compute and write one chunk's part, or keep a valid part already there (so a task run
    twice writes once); ``guard()`` is called just before the part is committed (it raises to
    refuse: see :func:`jaxvib.store.atomic.write_bytes`)."""
    kept = store.kept_chunk(out_dir, job.spec, chunk, start, stop)
    if kept is not None:
        return kept
    t0 = time.perf_counter()
    table, failed = finish_chunk(job, start_chunk(job, start, stop))
    return store.write_chunk(out_dir, job.spec, chunk, start, stop, table, failed, t0, guard=guard)


def recompute_rows(job: ChunkJob, pieces) -> list[pa.Table]:
    """The rows ``start + offsets`` of each (start, stop, offsets) in ``pieces``, computed
    afresh as a chunk computes them (sampled by global id, evaluated in the evaluator's own
    batches: every piece's rows in one pass, so few rows of many parts cost few batches)."""
    if not pieces:
        return []
    names = job.spec.inputs
    chosen = [job.study.sample_inputs(start, stop) for start, stop, _ in pieces]
    pairs = list(zip(chosen, (offsets for _, _, offsets in pieces), strict=True))
    together = {k: np.concatenate([x[k][offsets] for x, offsets in pairs]) for k in names}
    rows = job.evaluator.finish(job.evaluator.submit(together))
    gradient = rows.gradient_of(names) if job.spec.gradients else None
    table = rows_table(job.spec, 0, together, rows, gradient)
    ids = np.concatenate([start + offsets for start, _, offsets in pieces]).astype(np.int64)
    table = table.set_column(0, table.schema.field(0), pa.array(ids, type=pa.int64()))
    bounds = np.cumsum([0, *(len(offsets) for _, _, offsets in pieces)])
    return [table.slice(a, b - a) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
