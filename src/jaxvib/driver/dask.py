"""Dask executor: the chunks as tasks on a local Dask cluster or an existing scheduler.

An executor only (the run loop is :func:`jaxvib.driver.run_study`). A task carries the
study's canonical TOML, its hash, the client's build id, chunk ids and the output directory;
the worker builds the compiled evaluator once per process (cached by study hash) and writes
its own parts with the store's atomic writer, so a re-run task skips a part already whole.
Workers write under the client's directory lock; a per-chunk ``lockf`` record lock serialises
two copies of one task. Dask is optional: ``pip install 'jaxvib[dask]'``.

Trust: Dask sends task results back pickled, and unpickling runs code, so ``--scheduler``
must name a cluster trusted as much as this process (the local cluster listens on 127.0.0.1
only, without a dashboard).

Traps (measured on 2 cores): two JAX computations at once in one process deadlock jaxlib's
batched eigh, so workers run one thread each and a process lock serialises tasks;
``dask.dataframe.to_parquet`` is not atomic and is not used.
"""

from __future__ import annotations

import fcntl
import math
import os
import sys
import threading
import uuid
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from jaxvib import store
from jaxvib.driver.chunk import cpu_cores, run_chunk
from jaxvib.jaxsetup import configure

try:
    import dask
    import distributed
    import distributed.comm
except ImportError:  # pragma: no cover - exercised without the extra installed
    dask = distributed = None

CONNECT_TIMEOUT_S = 5.0  # default bound on reaching a scheduler (--connect-timeout)
WORKER_WAIT_S = 60.0  # how long to wait for a first worker on a scheduler that has none
MAX_TASKS = 10_000  # more missing chunks than this are grouped, several chunks per task
CHUNK_LOCK = f"{store.RUN_DIR}/chunks.lock"
_EVALUATORS: OrderedDict = OrderedDict()
_TASK_LOCK = threading.Lock()  # one JAX computation at a time per process


class ClusterError(ValueError):
    """The cluster cannot run the study; the message says which and why."""


def _require() -> None:
    if distributed is None:
        raise ClusterError(
            "a Dask cluster (workers or scheduler) needs Dask, which is not installed: "
            "pip install 'jaxvib[dask]' (or run without them: a local process pool is used "
            "for large studies)"
        )


def build_id() -> str:
    """This process's jaxvib version and source fingerprint (client and workers compare)."""
    from jaxvib import _version

    return f"{_version.__version__} (code {store.code_fingerprint()})"


def worker_evaluator(study):
    """This process's compiled evaluator of ``study``, built on first use and then reused."""
    from jaxvib.evaluate import BatchEvaluator

    configure()  # float64 and the compile cache; a local cluster's env asks for one device
    key = (study.content_hash(), int(study.chunk_size))
    if key not in _EVALUATORS:
        _EVALUATORS[key] = BatchEvaluator(study)
        while len(_EVALUATORS) > 4:
            _EVALUATORS.popitem(last=False)
    _EVALUATORS.move_to_end(key)
    return _EVALUATORS[key]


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


def run_chunks_task(study_text, study_hash, version, chunks, out_dir) -> list[dict]:
    """One Dask task: compute and write ``chunks`` [(chunk, start, stop)] into ``out_dir``."""
    from jaxvib.study import parse_study_text

    try:
        where = distributed.get_worker().address
    except ValueError:
        where = f"pid {os.getpid()}"
    if build_id() != version:
        raise ClusterError(
            f"worker {where} runs jaxvib {build_id()}, the client {version}: "
            "install the same jaxvib (same version and source) on every worker"
        )
    study = parse_study_text(study_text, source=f"<study sent to worker {where}>")
    if study.content_hash() != study_hash:
        raise ClusterError(
            f"worker {where} computes study hash {study.content_hash()[:12]}, the client "
            f"{study_hash[:12]}: its packages (jaxvib, scipy) differ from the client's"
        )
    out = Path(out_dir)
    if not (out / store.MANIFEST_NAME).is_file():
        raise ClusterError(
            f"worker {where} cannot see {out / store.MANIFEST_NAME}: the output directory "
            "must be on storage shared by every worker, at the same path as on the client"
        )
    records = []
    with _TASK_LOCK:
        evaluator = worker_evaluator(study)
        for chunk, start, stop in chunks:
            with _chunk_lock(out, int(chunk)):
                record = run_chunk(study, int(chunk), int(start), int(stop), out, evaluator)
            records.append({**record, "worker": where})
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
    quiet_http = {
        "distributed.worker.multiprocessing-method": "spawn",
        "distributed.scheduler.http.routes": [],
    }
    with dask.config.set(quiet_http):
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
    import asyncio
    import concurrent.futures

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
    """Chunks as Dask tasks: ``workers=N`` (a local cluster) or ``scheduler=ADDRESS``."""

    name = "dask"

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
        self._cluster_cm = None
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
        self.workers, self.by_worker, self.tasks = 0, {}, 0

    def describe(self) -> str:
        return f"{self.workers} Dask worker(s) at {self.address}"

    def alive_pids(self) -> set[int]:
        return set()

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

    def run(self, study, out_dir: Path, chunks) -> Iterator[dict]:
        if not chunks:
            return
        self.workers = self._wait_for_workers()
        size = self.chunks_per_task or max(1, math.ceil(len(chunks) / MAX_TASKS))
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
                for record in records:
                    self.by_worker[record["worker"]] = self.by_worker.get(record["worker"], 0) + 1
                    yield record
        except BaseException:
            self.client.cancel(list(pending.futures))
            raise

    def close(self) -> None:
        client = getattr(self, "client", None)
        if client is not None:
            client.close()
            self.client = None
        if self._cluster_cm is not None:
            self._cluster_cm.__exit__(None, None, None)
            self._cluster_cm = None
