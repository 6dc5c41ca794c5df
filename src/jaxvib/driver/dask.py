"""Dask executor: the chunks as tasks on a local Dask cluster or an existing scheduler.

An executor only (the run loop is :func:`jaxvib.driver.run_study`). A task carries the
study's canonical TOML, its hash, the client's build id, chunk ids and the output directory;
the worker builds the compiled evaluator once per process (cached by study hash) and writes
its own parts with the store's atomic writer, so a re-run task skips a part already whole.
Workers write under the client's directory lock; a per-chunk ``lockf`` record lock serialises
two copies of one task. Dask is optional: ``pip install 'jaxvib[dask]'``.

Trust: Dask sends task results back pickled, and unpickling runs code, so ``scheduler=``
must name a cluster trusted as much as this process (the local cluster listens on 127.0.0.1
only, without a dashboard).

Traps: two JAX computations at once in one process deadlock jaxlib's batched eigh, so workers
run one thread each and a process lock serialises tasks; ``dask.dataframe.to_parquet`` is not
atomic and is not used.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import fcntl
import math
import os
import sys
import threading
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

from jaxvib import _version, store
from jaxvib.driver.chunk import ExecutorError, run_chunk, worker_job
from jaxvib.jaxsetup import cpu_cores
from jaxvib.store import ChunkRecord

try:
    import dask
    import distributed
    import distributed.comm
except ImportError:  # pragma: no cover - exercised without the extra installed
    dask = distributed = None

CONNECT_TIMEOUT_S = 5.0  # default bound on reaching a scheduler (``connect_timeout``)
WORKER_WAIT_S = 60.0  # how long to wait for a first worker on a scheduler that has none
MAX_TASKS = 10_000  # more missing chunks than this are grouped, several chunks per task
CHUNK_LOCK = f"{store.RUN_DIR}/chunks.lock"
_TASK_LOCK = threading.Lock()  # one JAX computation at a time per process


class ClusterError(ExecutorError):
    """The cluster cannot run the study; the message says which and why."""


@dataclass(frozen=True)
class ClusterUse:
    """The Dask cluster a run used: its scheduler, the workers it found, the tasks sent."""

    scheduler: str
    workers: int
    tasks: int


def _require() -> None:
    if distributed is None:
        raise ClusterError(
            "a Dask cluster (workers or scheduler) needs Dask, which is not installed: "
            "pip install 'jaxvib[dask]' (or run without them: a local process pool is used "
            "for large studies)"
        )


def build_id() -> str:
    """This process's jaxvib version and source fingerprint (client and workers compare)."""
    return f"{_version.__version__} (code {store.code_fingerprint()})"


@contextmanager
def _chunk_lock(out_dir: Path, chunk: int):
    path = Path(out_dir) / CHUNK_LOCK
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
    except OSError as exc:
        kind = "a symbolic link" if path.is_symlink() else "not usable"
        raise store.StoreError(f"{path}: is {kind} ({exc.strerror}); remove it") from None
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX, 1, chunk, os.SEEK_SET)
        yield
    finally:
        os.close(fd)


def run_chunks_task(study_text, study_hash, version, chunks, out_dir) -> list[ChunkRecord]:
    """One Dask task: compute and write ``chunks`` [(chunk, start, stop)] into ``out_dir``."""
    try:
        where = distributed.get_worker().address
    except ValueError:
        where = f"pid {os.getpid()}"
    if build_id() != version:
        raise ClusterError(
            f"worker {where} runs jaxvib {build_id()}, the client {version}: "
            "install the same jaxvib (same version and source) on every worker"
        )
    out = Path(out_dir)
    records = []
    with _TASK_LOCK:
        # a local cluster's environment asks for one CPU device per worker process; the
        # evaluator compiles on its first chunk, after the checks
        job = worker_job(study_text, study_hash, f"worker {where}")
        if not (out / store.MANIFEST_NAME).is_file():
            raise ClusterError(
                f"worker {where} cannot see {out / store.MANIFEST_NAME}: the output directory "
                "must be on storage shared by every worker, at the same path as on the client"
            )
        for chunk, start, stop in chunks:
            with _chunk_lock(out, int(chunk)):
                record = run_chunk(job, int(chunk), int(start), int(stop), out)
            records.append(replace(record, worker=where))
    return records


@contextmanager
def local_cluster(n_workers: int):
    """A loopback ``LocalCluster`` of ``n_workers`` one-thread processes (0: one per core)."""
    _require()
    if n_workers < 0:
        raise ClusterError(f"workers must be >= 0 (0: one per core); got {n_workers}")
    # the processes are the parallelism: one device each; XLA_FLAGS is inherited from this
    # process, so the workers compute with its flags (jaxvib.XLA_FLAGS) and give its bits
    env = {"JAXVIB_CPU_DEVICES": "1"}
    # distributed's scheduler always starts an HTTP server (on :8787 when given no address,
    # even with the dashboard off): here it gets no routes, an ephemeral loopback port and
    # no dashboard, so a local run serves nothing and takes no well-known port
    # and its workers' statistical profiler (every thread's stack sampled every 10 ms, for a
    # dashboard a local run does not serve) is off: it takes the GIL a hundred times a second
    # beside the chunks' work
    quiet = {
        "distributed.worker.multiprocessing-method": "spawn",
        "distributed.scheduler.http.routes": [],
        "distributed.worker.profile.enabled": False,
    }
    with dask.config.set(quiet):
        cluster = distributed.LocalCluster(
            n_workers=n_workers or cpu_cores(),
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            scheduler_kwargs={"dashboard": False},
            env=env,
        )
        try:
            yield cluster
        finally:
            cluster.close()


async def _handshake(address: str, timeout: float) -> None:
    comm = await distributed.comm.connect(address, timeout=timeout)
    await comm.close()


def probe(address: str, timeout: float) -> None:
    """Connect to ``address`` and complete Dask's handshake within ``timeout`` s.

    distributed's ``connect`` bounds the TCP connect but then awaits the peer's handshake
    without a bound, so a listener that accepts and never answers hangs a ``Client``; this
    probe bounds the whole exchange (in a fresh event loop, on a helper thread)."""

    def attempt():
        return asyncio.run(asyncio.wait_for(_handshake(address, timeout), timeout))

    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        pool.submit(attempt).result(timeout=timeout + 5)


def connect(address: str, *, timeout: float = CONNECT_TIMEOUT_S):
    """A client on the scheduler at ``address``; :class:`ClusterError` within ``timeout`` s
    if it does not answer (also a listener that accepts and never speaks)."""
    _require()
    try:
        probe(address, timeout)
        with dask.config.set({"distributed.comm.timeouts.connect": f"{timeout}s"}):
            return distributed.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        detail = str(exc) or "no connection and handshake completed in time"
        raise ClusterError(
            f"no Dask scheduler answers at {address!r} within {timeout:g} s "
            f"({type(exc).__name__}: {detail});"
            " start one with `dask scheduler` and pass its "
            "address, e.g. tcp://HOST:8786"
        ) from None


class DaskExecutor:
    """Chunks as Dask tasks: ``workers=N`` (a local cluster) or ``scheduler=ADDRESS``.

    The workers compile their own evaluators: ``compilations`` is 0 here."""

    compilations = 0

    def __init__(
        self,
        *,
        workers=None,
        scheduler=None,
        connect_timeout=CONNECT_TIMEOUT_S,
        chunks_per_task=None,
        worker_wait=WORKER_WAIT_S,
    ):
        _require()
        if (workers is None) == (scheduler is None):
            raise ClusterError("give exactly one of workers=N and scheduler=ADDRESS")
        self._cluster_cm, self.client = None, None
        if workers is not None:
            self._cluster_cm = local_cluster(workers)
            cluster = self._cluster_cm.__enter__()
            address, timeout = cluster.scheduler_address, max(connect_timeout, 30.0)
        else:
            address, timeout = scheduler, connect_timeout
        try:
            self.client = connect(address, timeout=timeout)
        except BaseException:
            self.close()
            raise
        self.address, self.chunks_per_task, self.worker_wait = address, chunks_per_task, worker_wait
        self.workers, self.tasks = 0, 0

    def describe(self) -> str:
        return f"{self.workers} Dask worker(s) at {self.address}"

    def cluster(self) -> ClusterUse:
        return ClusterUse(self.address, self.workers, self.tasks)

    def _wait_for_workers(self) -> int:
        if not self.client.nthreads():
            try:
                self.client.wait_for_workers(1, timeout=self.worker_wait)
            except TimeoutError:
                raise ClusterError(
                    f"the scheduler at {self.address} has no workers after {self.worker_wait:g}"
                    f" s; start some with `dask worker {self.address} --nthreads 1`"
                ) from None
        for addr, n in self.client.nthreads().items():
            if n > 1:
                sys.stderr.write(
                    f"warning: worker {addr} has {n} threads; jaxvib runs one task "
                    "at a time per worker process (start workers with --nthreads 1)\n"
                )
        return len(self.client.nthreads())

    def run(
        self, study, out_dir: Path, chunks: Sequence[tuple[int, int, int]]
    ) -> Iterator[ChunkRecord]:
        if not chunks:
            return
        self.workers = self._wait_for_workers()
        size = self.chunks_per_task or max(1, math.ceil(len(chunks) / MAX_TASKS))
        chunks = list(chunks)
        groups = [chunks[i : i + size] for i in range(0, len(chunks), size)]
        self.tasks = len(groups)
        text, digest, run_id = study.to_toml(), study.content_hash(), uuid.uuid4().hex[:8]
        pending = distributed.as_completed(loop=self.client.loop)
        for group in groups:
            pending.add(
                self.client.submit(
                    run_chunks_task,
                    text,
                    digest,
                    build_id(),
                    [tuple(c) for c in group],
                    str(Path(out_dir).resolve()),
                    key=f"jaxvib-chunk-{group[0][0]:06d}-{run_id}",
                    pure=False,
                )
            )
        try:
            for future in pending:
                try:
                    records = future.result()
                except Exception as exc:
                    raise ClusterError(
                        f"a task ({future.key}) failed on the cluster: {type(exc).__name__}: {exc}"
                    ) from exc
                future.release()
                yield from records
        except BaseException:
            self.client.cancel(list(pending.futures))
            raise

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self._cluster_cm is not None:
            self._cluster_cm.__exit__(None, None, None)
            self._cluster_cm = None
