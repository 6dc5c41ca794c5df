"""In-process executor: one compiled evaluator in this process, a writer thread for I/O.

JAX runs only in the calling thread; the writer thread does pyarrow I/O only. Its queue holds
at most one chunk, and at most two chunks are being evaluated (the next one's compiled pass
runs on the devices while the host finishes this one: tracking, labels, rows), so memory is
bounded by the chunk size, not by N.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from jaxvib import store
from jaxvib.driver.chunk import finish_chunk, start_chunk


class _Writer(threading.Thread):
    def __init__(self, study, out_dir: Path):
        super().__init__(daemon=True, name="jaxvib-writer")
        self.study, self.out_dir = study, out_dir
        self.todo: queue.Queue = queue.Queue(maxsize=1)
        self.written: queue.Queue = queue.Queue()
        self.error: BaseException | None = None

    def run(self) -> None:
        while (item := self.todo.get()) is not None:
            if self.error is not None:
                continue
            record, table = item
            try:
                meta = store.part_metadata(
                    self.study, record["chunk"], record["start"], record["stop"]
                )
                record["sha256"] = store.write_part(self.out_dir, record["chunk"], table, meta)
                self.written.put(record)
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

    def drain(self) -> Iterator[dict]:
        while True:
            try:
                yield self.written.get_nowait()
            except queue.Empty:
                return


class InProcess:
    """Compute every chunk in this process (one compiled evaluator, reused)."""

    name = "in-process"

    def __init__(self, evaluator=None):
        self.evaluator = evaluator
        self.workers = 1

    def describe(self) -> str:
        return "in-process"

    def alive_pids(self) -> set[int]:
        return set()

    def run(self, study, out_dir: Path, chunks) -> Iterator[dict]:
        if not chunks:
            return
        if self.evaluator is None:
            from jaxvib.evaluate import BatchEvaluator

            self.evaluator = BatchEvaluator(study)
        writer = _Writer(study, Path(out_dir))
        writer.start()
        try:
            ahead = None  # (chunk, start, stop, t0, started): evaluating on the devices
            for item in [*chunks, None]:
                started = None
                if item is not None:
                    t0 = time.perf_counter()
                    started = (*item, t0, start_chunk(study, item[1], item[2], self.evaluator))
                if ahead is not None:
                    chunk, start, stop, t0, work = ahead
                    table, failed = finish_chunk(study, work, self.evaluator)
                    record = {"chunk": chunk, "start": start, "stop": stop, "rows": stop - start}
                    record.update(failed=failed, skipped=False, pid=os.getpid())
                    record["seconds"] = time.perf_counter() - t0
                    writer.put((record, table))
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
