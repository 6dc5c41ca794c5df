"""A persistent pool of local worker processes (``spawn``), each compiling the study once.

Each worker inherits this process's environment, so it computes with the same XLA flags
(:data:`jaxvib.XLA_FLAGS`) and gives the same bits; it receives the study as its canonical
TOML (never a pickled jitted function), builds one compiled evaluator in its initializer,
and writes its own parts atomically; the parent only submits chunk ids and collects small
records. At most two chunks per worker are in flight, so the parent's memory does not grow
with N. A worker that dies ends the run with :class:`~jaxvib.driver.executors.ExecutorError`
(the parts written are kept).

The writer lock is held by the parent, so a worker must write nothing once the parent is
gone or its run is over: on Linux the kernel kills it with its parent (``PR_SET_PDEATHSIG``,
SIGKILL; kill -9 of the parent included), elsewhere a thread polls ``getppid`` every
:data:`PARENT_POLL_S`; and just before each part's rename the worker checks that its parent
lives and that the parent's run still holds the lock (a flag the parent clears before it
lets the lock go) and, on Linux, that the parent has not begun to exit (a killed process
lets its lock go before its children see it gone), else the part is discarded. A part that
still slips through the microseconds between that check and the rename is one the manifest
never recorded: the next run sets it aside (:func:`jaxvib.store.open_run`). While a pool
runs in the main thread, a SIGTERM the program does not handle ends the run as an exception
(exit status 143), so the workers are stopped and their queues released, not leaked.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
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
_PARENT: int | None = None  # in a worker process: the PID of the process that started it
_RUNNING = None  # in a worker process: the parent's flag "a run holds the lock" (RawValue)
PARENT_POLL_S = 0.01  # how often a worker checks that the process that started it lives
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _die_with_parent() -> bool:
    """Ask Linux to SIGKILL this process when its parent dies; False where it cannot. The
    signal follows the parent *thread* that spawned the worker: :class:`ProcessPool` keeps a
    pool to the thread that made it, which also spawns its workers (``submit``)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


_PF_EXITING = 0x4  # linux/sched.h: set on a task as it begins to exit, before its files close


def _exiting(pid: int) -> bool:
    """Whether process ``pid`` has begun to exit (Linux: its /proc flags). A process killed
    with SIGKILL frees its memory, then its files (its flock goes), and only then are its
    children re-parented: through that window ``getppid`` still names it."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()
    except OSError:  # the process is gone, or there is no /proc to ask (not Linux)
        return Path("/proc/self/stat").exists()
    return fields[0] in (b"Z", b"X") or bool(int(fields[6]) & _PF_EXITING)


def _exit_with_parent(parent: int) -> None:
    """End this worker as soon as ``parent`` is no longer its parent (it died: the worker
    was re-parented): the kernel's death signal where it has one, and a daemon thread
    polling ``getppid`` (every POSIX system) in any case."""
    _die_with_parent()
    if os.getppid() != parent:  # it died before the death signal was asked for
        os._exit(70)

    def watch():  # also ends a worker whose parent is still exiting (see _exiting)
        while os.getppid() == parent and not _exiting(parent):
            time.sleep(PARENT_POLL_S)
        os._exit(70)  # no cleanup: the parent's lock is gone, nothing may be written now

    threading.Thread(target=watch, daemon=True, name="jaxvib-parent-watch").start()


class CommitRefused(RuntimeError):
    """A worker's part was discarded before its rename: its parent or the parent's run ended."""


def _commit_guard() -> None:
    """Called just before a worker renames a part into place (see the module doc)."""
    if os.getppid() != _PARENT or _exiting(_PARENT):
        os._exit(70)  # the parent is gone or going, its lock with it: write nothing
    if _RUNNING is not None and not _RUNNING.value:
        raise CommitRefused("the run that asked for this chunk has ended; part discarded")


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


def _init_worker(study_text: str, study_hash: str, parent: int, running) -> None:
    global _JOB, _PARENT, _RUNNING
    _PARENT, _RUNNING = parent, running
    _exit_with_parent(parent)
    import jax  # heavy: configured here, before anything in this worker has run

    # the parallelism comes from the processes: one CPU device each (nothing has run yet, so
    # this still applies)
    jax.config.update("jax_num_cpu_devices", 1)
    _JOB = worker_job(study_text, study_hash, f"pool worker pid {os.getpid()}")


def _task(chunk: int, start: int, stop: int, out_dir: str) -> ChunkRecord:
    return run_chunk(_JOB, chunk, start, stop, Path(out_dir), guard=_commit_guard)


class ProcessPool:
    """``ProcessPool(n)``: n spawned worker processes, kept for every run given to it (from
    the thread that made them: see :func:`_die_with_parent`)."""

    def __init__(self, workers: int):
        if workers < 1:
            raise ValueError(f"a process pool needs >= 1 worker; got {workers}")
        self.workers = int(workers)
        self._pool: ProcessPoolExecutor | None = None
        self._key: str | None = None
        self._running = None  # shared with the workers: 1 while a run holds the lock
        self._owner = None  # the thread that spawns the workers (their death signal's parent)
        self.compilations = 0

    def describe(self) -> str:
        return f"{self.workers} local worker process(es)"

    def cluster(self) -> None:
        return None

    def _ensure(self, study) -> ProcessPoolExecutor:
        key, here = f"{study.content_hash()}:{study.chunk_size}", threading.current_thread()
        if self._pool is not None and (self._key != key or self._owner is not here):
            self.close()  # another study, or a thread that did not spawn these workers
        if self._pool is None:
            context = multiprocessing.get_context("spawn")
            self._running = context.RawValue("b", 0)  # shared memory: no lock, no semaphore
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=context,
                initializer=_init_worker,
                initargs=(study.to_toml(), study.content_hash(), os.getpid(), self._running),
            )
            self._key, self._owner = key, here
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
        self._running.value = 1
        try:
            with _sigterm_as_exit():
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
        except BaseException:  # interrupted, or abandoned (GeneratorExit): stop the workers
            self._running.value = 0
            for future in pending:
                future.cancel()
            self.close(stop=True)
            raise
        finally:
            if self._running is not None:
                self._running.value = 0  # before the caller lets the lock go

    def close(self, *, stop: bool = False) -> None:
        """Shut the workers down (after their current chunks; ``stop``: at once)."""
        if self._pool is not None:
            if stop:
                _terminate_workers(self._pool)
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    """SIGTERM every worker of ``pool`` (its own method from Python 3.14 on)."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()


@contextmanager
def _sigterm_as_exit():
    """In the main thread, with SIGTERM left at its default (the program did not handle it):
    a SIGTERM raises SystemExit(143) instead of ending the process on the spot, so the run
    stops its workers and releases their queues (unhandled, it left "leaked semaphore
    objects"). Elsewhere nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def stop(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
