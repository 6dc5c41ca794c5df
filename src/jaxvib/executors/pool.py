"""A persistent pool of local worker processes (``spawn``), each compiling the study once.

Each worker runs with one XLA thread (:data:`~jaxvib.executors.chunk.WORKER_XLA_FLAGS`),
receives the study as its canonical TOML (never a pickled jitted function), builds one
compiled evaluator in its initializer, and writes its own parts atomically; the parent only
submits chunk ids and collects small records. At most two chunks per worker are in flight,
so the parent's memory does not grow with N. The writer lock is held by the parent.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import types
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from pathlib import Path

from jaxvib.executors.chunk import WORKER_XLA_FLAGS, run_chunk
from jaxvib.jaxsetup import configure

_STATE: dict = {}  # in a worker process: the study and its compiled evaluator


@contextmanager
def _main_not_rerun():
    """Start spawned workers without re-running the caller's ``__main__`` (a user script
    without an ``if __name__ == "__main__"`` guard would otherwise run again in each
    worker): multiprocessing re-imports the main module only if it has a file or a spec, and
    the workers need nothing from it."""
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        sys.modules["__main__"] = main


def _init_worker(study_text: str, study_hash: str, xla_flags: str) -> None:
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {xla_flags}".strip()
    import jax

    # the parallelism comes from the processes: one CPU device each (nothing has run yet, so
    # this still applies); then float64 and the compile cache, as in the parent
    jax.config.update("jax_num_cpu_devices", 1)
    configure()
    from jaxvib.evaluate import BatchEvaluator
    from jaxvib.study import parse_study_text

    study = parse_study_text(study_text, source="<study sent to a pool worker>")
    if study.content_hash() != study_hash:
        raise RuntimeError("pool worker computes another study hash than its parent")
    _STATE["study"], _STATE["evaluator"] = study, BatchEvaluator(study)


def _task(chunk: int, start: int, stop: int, out_dir: str) -> dict:
    return run_chunk(_STATE["study"], chunk, start, stop, Path(out_dir), _STATE["evaluator"])


class ProcessPool:
    """``ProcessPool(n)``: n spawned worker processes, kept for every run given to it."""

    name = "pool"

    def __init__(self, workers: int, *, xla_flags: str = WORKER_XLA_FLAGS):
        if workers < 1:
            raise ValueError(f"a process pool needs >= 1 worker; got {workers}")
        self.workers, self.xla_flags = int(workers), xla_flags
        self._pool: ProcessPoolExecutor | None = None
        self._key: str | None = None
        self.compilations = 0

    def describe(self) -> str:
        return f"{self.workers} local worker process(es)"

    def _ensure(self, study) -> ProcessPoolExecutor:
        key = study.content_hash() + f":{study.chunk_size}"
        if self._pool is not None and self._key != key:
            self.close()
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker,
                initargs=(study.to_toml(), study.content_hash(), self.xla_flags),
            )
            self._key = key
            self.compilations += self.workers
        return self._pool

    def alive_pids(self) -> set[int]:
        procs = getattr(self._pool, "_processes", None) or {}
        return {p.pid for p in procs.values() if p.is_alive()}

    def run(self, study, out_dir: Path, chunks) -> Iterator[dict]:
        if not chunks:
            return
        pool = self._ensure(study)
        todo = list(chunks)[::-1]
        pending = set()
        try:
            while todo or pending:
                with _main_not_rerun():  # submit may start a worker
                    while todo and len(pending) < 2 * self.workers:
                        chunk, start, stop = todo.pop()
                        pending.add(pool.submit(_task, chunk, start, stop, str(out_dir)))
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    yield future.result()
        except BaseException:
            for future in pending:
                future.cancel()
            raise

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
