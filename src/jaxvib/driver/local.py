"""In-process executor: one compiled evaluator in this process, a writer thread for I/O.

JAX runs only in the calling thread; the writer thread does pyarrow I/O only. Its queue holds
at most one chunk, and at most two chunks are being evaluated (the next one's compiled pass
runs on the devices while the host finishes this one: tracking, labels, rows), so memory is
bounded by the chunk size, not by N.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from jaxvib import store
from jaxvib.driver.chunk import ChunkJob, chunk_job, finish_chunk, start_chunk
from jaxvib.store import ChunkRecord


class _Writer(threading.Thread):
    """Writes each (chunk, start, stop, table, failed, t0) it is given as the chunk's part."""

    def __init__(self, job: ChunkJob, out_dir: Path):
        super().__init__(daemon=True, name="jaxvib-writer")
        self.job, self.out_dir = job, out_dir
        self.todo: queue.Queue = queue.Queue(maxsize=1)
        self.written: queue.Queue[ChunkRecord] = queue.Queue()
        self.error: BaseException | None = None

    def run(self) -> None:
        while (item := self.todo.get()) is not None:
            if self.error is not None:
                continue
            try:
                self.written.put(store.write_chunk(self.out_dir, self.job.spec, *item))
            except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
                self.error = exc

    def put(self, item) -> None:
        while True:
            if self.error is not None:
                raise self.error
            try:
                self.todo.put(item, timeout=0.5)
                return
            except queue.Full:
                continue

    def drain(self) -> Iterator[ChunkRecord]:
        while True:
            try:
                yield self.written.get_nowait()
            except queue.Empty:
                return


class InProcess:
    """Compute every chunk in this process (one compiled evaluator, reused)."""

    def __init__(self, evaluator=None):
        self.evaluator = evaluator

    def describe(self) -> str:
        return "in-process"

    def cluster(self) -> None:
        return None

    def run(
        self, study, out_dir: Path, chunks: Sequence[tuple[int, int, int]]
    ) -> Iterator[ChunkRecord]:
        if not chunks:
            return
        kept = self.evaluator
        if kept is not None and kept.study.content_hash() != study.content_hash():
            kept = None  # an evaluator of another study's rows: this study gets its own
        job = chunk_job(study, kept)
        self.evaluator = job.evaluator
        writer = _Writer(job, Path(out_dir))
        writer.start()
        try:
            ahead = None  # (chunk, start, stop, t0, started): evaluating on the devices
            for item in [*chunks, None]:
                started = None
                if item is not None:
                    t0 = time.perf_counter()
                    started = (*item, t0, start_chunk(job, item[1], item[2]))
                if ahead is not None:
                    chunk, start, stop, t0, work = ahead
                    table, failed = finish_chunk(job, work)
                    writer.put((chunk, start, stop, table, failed, t0))
                    del table, work
                    yield from writer.drain()
                ahead = started
        finally:
            writer.todo.put(None)
            writer.join()
        if writer.error is not None:
            raise writer.error
        yield from writer.drain()

    @property
    def compilations(self) -> int:
        return self.evaluator.compilations if self.evaluator is not None else 0

    def close(self) -> None:
        pass
