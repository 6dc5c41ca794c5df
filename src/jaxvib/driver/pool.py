"""A persistent pool of local worker processes (``spawn``), each compiling the study once.

Each worker inherits this process's environment, so it computes with the same XLA flags
(:data:`jaxvib.XLA_FLAGS`) and gives the same bits; it receives the study as its canonical
TOML (never a pickled jitted function), builds one compiled evaluator in its initializer,
and writes its own parts atomically; the parent only submits chunk ids and collects small
records. At most two chunks per worker are in flight, so the parent's memory does not grow
with N. The writer lock is held by the parent, so a worker ends itself within
:data:`PARENT_POLL_S` of its parent's death (kill -9 and an unhandled SIGTERM included): it
never writes under another run's lock. A worker that dies ends the run with
:class:`~jaxvib.driver.executors.ExecutorError` (the parts written are kept).
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time
import types
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path

from jaxvib.driver.chunk import ChunkJob, ExecutorError, run_chunk, worker_job
from jaxvib.store import ChunkRecord

_JOB: ChunkJob | None = None  # in a worker process: its study's job, set by the initializer
PARENT_POLL_S = 0.1  # how often a worker checks that the process that started it lives


def _exit_with_parent(parent: int) -> None:
    """End this worker as soon as ``parent`` is no longer its parent (it died: the worker
    was re-parented), from a daemon thread. Polling ``getppid`` works on every POSIX system
    and, unlike Linux's PR_SET_PDEATHSIG, does not depend on which parent thread spawned."""

    def watch():
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(70)  # no cleanup: the parent's lock is gone, nothing may be written now

    threading.Thread(target=watch, daemon=True, name="jaxvib-parent-watch").start()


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


def _init_worker(study_text: str, study_hash: str, parent: int) -> None:
    global _JOB
    _exit_with_parent(parent)
    import jax  # heavy: configured here, before anything in this worker has run

    # the parallelism comes from the processes: one CPU device each (nothing has run yet, so
    # this still applies)
    jax.config.update("jax_num_cpu_devices", 1)
    _JOB = worker_job(study_text, study_hash, f"pool worker pid {os.getpid()}")


def _task(chunk: int, start: int, stop: int, out_dir: str) -> ChunkRecord:
    return run_chunk(_JOB, chunk, start, stop, Path(out_dir))


class ProcessPool:
    """``ProcessPool(n)``: n spawned worker processes, kept for every run given to it."""

    def __init__(self, workers: int):
        if workers < 1:
            raise ValueError(f"a process pool needs >= 1 worker; got {workers}")
        self.workers = int(workers)
        self._pool: ProcessPoolExecutor | None = None
        self._key: str | None = None
        self.compilations = 0

    def describe(self) -> str:
        return f"{self.workers} local worker process(es)"

    def cluster(self) -> None:
        return None

    def _ensure(self, study) -> ProcessPoolExecutor:
        key = study.content_hash() + f":{study.chunk_size}"
        if self._pool is not None and self._key != key:
            self.close()
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker,
                initargs=(study.to_toml(), study.content_hash(), os.getpid()),
            )
            self._key = key
            self.compilations += self.workers
        return self._pool

    def run(
        self, study, out_dir: Path, chunks: Sequence[tuple[int, int, int]]
    ) -> Iterator[ChunkRecord]:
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
        except BrokenProcessPool as exc:
            self.close()  # a broken pool cannot be reused: the next run starts a new one
            raise ExecutorError(
                f"a pool worker process died while computing ({exc}; killed, or out of "
                f"memory); the parts written so far in {out_dir} are kept: run the study again "
                "to compute the rest"
            ) from None
        except BaseException:
            for future in pending:
                future.cancel()
            raise

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
