"""Run a study on Dask distributed: the same rows as :func:`jaxvib.engine.run_study`.

The client prepares the output directory with the engine's own functions (same refusal of a
different study, same handling of corrupt parts and leftover temporaries), then submits one
task per group of missing chunks. A task carries only the study's canonical TOML, its hash,
the jaxvib version, chunk ids and the output directory, never a pickled jitted function. On
the worker, :func:`run_chunks_task` parses the study, builds the study's compiled evaluator
once per worker process (cached by study hash and chunk size) and calls
:func:`jaxvib.engine.run_chunk` for each chunk: the engine's atomic part writer, names and
metadata, and a valid existing part is kept. So a task is idempotent, which matters because
a lost worker makes the scheduler re-run tasks, even ones that had finished on it. The client
gathers only the small status records (as they complete, for progress across workers) and
ends with :func:`jaxvib.engine.finalize`, which writes the manifest from the parts on disk.

Rows do not depend on the worker count or the order tasks finish in: every row is a pure
function of the study and its global sample id (see :mod:`jaxvib.engine`).

Known traps (measured on this project's 2-core machine): two JAX computations at once in one
process deadlock jaxlib's batched eigh/Cholesky, so workers run one thread each
(``threads_per_worker=1``, processes, ``spawn``) and a per-process lock serialises tasks on a
worker started with more threads; ``dask.dataframe.to_parquet`` is not atomic and is not used;
``--xla_force_host_platform_device_count`` deadlocked a vmapped eigh and is not used.

Usage::

    run_study_distributed(study, "runs/a", workers=2)                     # local cluster
    run_study_distributed(study, "/shared/a", scheduler="tcp://host:8786")  # existing one
"""

from __future__ import annotations

import fcntl
import math
import os
import sys
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from jaxvib import engine, store
from jaxvib.evaluate import BatchEvaluator

# One XLA thread per worker process (Eigen's intra-op pool off): the cluster's parallelism
# comes from its processes; measured as fast as or faster than XLA's default threads with
# two workers on 2 cores, which oversubscribe them (benchmarks/workers.py).
WORKER_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
CONNECT_TIMEOUT_S = 5.0  # how long to try reaching a scheduler before giving up
WORKER_WAIT_S = 60.0  # how long to wait for a first worker on a scheduler that has none
MAX_TASKS = 10_000  # more missing chunks than this are grouped, several chunks per task
EVALUATOR_CACHE_SIZE = 4  # compiled studies kept per worker process
LOCK_NAME = ".chunks.lock"  # byte c of this hidden file is locked while chunk c is written

_EVALUATORS: OrderedDict[tuple[str, int], BatchEvaluator] = OrderedDict()
_TASK_LOCK = threading.Lock()  # one JAX computation at a time per process, whatever nthreads


class ClusterError(ValueError):
    """The cluster cannot run the study (no scheduler answers, a worker cannot see the output
    directory or runs another jaxvib version, tasks failed); the message says which and why."""


# ---------------------------------------------------------------------------------------------
# the worker side


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except ValueError:  # not inside a Dask worker (called directly)
        return f"pid {os.getpid()}"


def worker_evaluator(study) -> BatchEvaluator:
    """This process's compiled evaluator of ``study``, built on first use and then reused."""
    key = (study.content_hash(), int(study.chunk_size))
    evaluator = _EVALUATORS.get(key)
    if evaluator is None:
        evaluator = BatchEvaluator(study)
        _EVALUATORS[key] = evaluator
        while len(_EVALUATORS) > EVALUATOR_CACHE_SIZE:
            _EVALUATORS.popitem(last=False)
    else:
        _EVALUATORS.move_to_end(key)
    return evaluator


def build_id() -> str:
    """This process's jaxvib version and source fingerprint, which client and workers share."""
    import jaxvib

    return f"{jaxvib.__version__} (code {store.code_fingerprint()})"


def run_chunks_task(
    study_text: str, study_hash: str, version: str, chunks: list[int], out_dir: str
) -> list[dict]:
    """One Dask task: compute and write ``chunks`` of the study into ``out_dir``.

    ``study_text`` is the study's canonical TOML (``Study.to_toml``), ``study_hash`` its
    ``content_hash`` on the client and ``version`` the client's jaxvib version with its source
    fingerprint (:func:`jaxvib.store.code_fingerprint`); a worker that would compute other rows
    (another jaxvib, a patched source, another scipy) refuses with :class:`ClusterError`.
    Returns one :func:`jaxvib.engine.run_chunk` record per chunk, plus ``worker`` (address)
    and ``pid``. Idempotent: a chunk whose valid part exists is skipped (``skipped=True``).
    """
    from jaxvib.study import parse_study_text

    where = _worker_address()
    mine = build_id()
    if mine != version:
        raise ClusterError(
            f"worker {where} runs jaxvib {mine}, the client {version}: "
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
        for chunk in chunks:
            with _chunk_lock(out, int(chunk)):
                record = engine.run_chunk(study, int(chunk), out, evaluator=evaluator)
            records.append({**record, "worker": where, "pid": os.getpid()})
    return records


@contextmanager
def _chunk_lock(out_dir: Path, chunk: int):
    """Hold an exclusive POSIX record lock on byte ``chunk`` of ``out_dir/.chunks.lock``.

    The scheduler may run one chunk twice at once (a worker it believed lost, a new run
    started while a stopped client's last tasks still run): the second task waits here, then
    ``run_chunk`` finds the part whole and skips it, so the chunk is computed once and no
    part is replaced while another task checks it. The kernel drops the lock if the process
    dies; record locks also work across hosts on NFS with a lock manager.
    """
    fd = os.open(out_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX, 1, chunk, os.SEEK_SET)
        yield
    finally:
        os.close(fd)  # releases this process's locks on the file (tasks run one at a time)


# ---------------------------------------------------------------------------------------------
# the client side


def cpu_cores() -> int:
    """CPU cores this process may run on (its affinity mask; all cores where unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - platforms without affinity masks
        return os.cpu_count() or 1


@contextmanager
def local_cluster(n_workers: int, *, single_thread_xla: bool = True):
    """A loopback ``LocalCluster`` of ``n_workers`` one-thread worker processes (``spawn``).

    ``n_workers=0`` means one per CPU core this process may use. ``single_thread_xla`` gives
    each worker :data:`WORKER_XLA_FLAGS` (added to any XLA_FLAGS of this process), measured
    as fast or faster than XLA's default threads (benchmarks/workers.py). Yields the
    cluster; closes it on exit.
    """
    import dask
    from distributed import LocalCluster

    if n_workers < 0:
        raise ClusterError(f"--workers must be >= 0 (0: one per core); got {n_workers}")
    n_workers = n_workers or cpu_cores()
    env = {}
    if single_thread_xla:
        env["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {WORKER_XLA_FLAGS}".strip()
    # spawn stays set while the cluster lives: a nanny reads it again to restart a lost worker
    with dask.config.set({"distributed.worker.multiprocessing-method": "spawn"}):
        cluster = LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            env=env,
        )
        try:
            yield cluster
        finally:
            cluster.close()


def connect(address: str, *, timeout: float = CONNECT_TIMEOUT_S):
    """A ``distributed.Client`` on the scheduler at ``address``; :class:`ClusterError` if it
    does not answer within ``timeout`` seconds."""
    from distributed import Client

    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise ClusterError(
            f"no Dask scheduler answers at {address!r} within {timeout:g} s "
            f"({type(exc).__name__}: {exc}); start one with `dask scheduler` and pass its "
            "address, e.g. --scheduler tcp://HOST:8786"
        ) from None


@contextmanager
def open_client(
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    connect_timeout: float = CONNECT_TIMEOUT_S,
    single_thread_xla: bool = True,
) -> Iterator:
    """A client on a new local cluster (``workers=N``) or on ``scheduler`` (an address)."""
    if (workers is None) == (scheduler is None):
        raise ClusterError("give exactly one of --workers N and --scheduler ADDRESS")
    if workers is not None:
        with local_cluster(workers, single_thread_xla=single_thread_xla) as cluster:
            client = connect(cluster.scheduler_address, timeout=max(connect_timeout, 30.0))
            try:
                yield client
            finally:
                client.close()
    else:
        client = connect(scheduler, timeout=connect_timeout)
        try:
            yield client
        finally:
            client.close()


def _wait_for_workers(client, address: str, timeout: float) -> dict[str, int]:
    """Worker address -> threads, after waiting up to ``timeout`` s for a first worker."""
    nthreads = client.nthreads()
    if not nthreads:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise ClusterError(
                f"the scheduler at {address} has no workers after {timeout:g} s; start some "
                f"with `dask worker {address} --nthreads 1 --nworkers K`"
            ) from None
        nthreads = client.nthreads()
    for addr, n in nthreads.items():
        if n > 1:
            sys.stderr.write(
                f"warning: worker {addr} has {n} threads; jaxvib runs one task at a time per "
                "worker process (start workers with --nthreads 1)\n"
            )
    return nthreads


def _groups(missing: list[tuple[int, int, int]], chunks_per_task: int | None) -> list[list[int]]:
    ids = [c for c, _, _ in missing]
    size = chunks_per_task or max(1, math.ceil(len(ids) / MAX_TASKS))
    if size < 1:
        raise ClusterError(f"chunks_per_task must be >= 1; got {chunks_per_task}")
    return [ids[i : i + size] for i in range(0, len(ids), size)]


def run_on_client(
    client,
    study,
    out_dir: Path | str | None = None,
    *,
    progress: bool = True,
    chunks_per_task: int | None = None,
    on_record: Callable[[dict], None] | None = None,
    worker_wait: float = WORKER_WAIT_S,
) -> dict:
    """Run (or resume) ``study`` into ``out_dir`` on the workers of ``client``.

    ``chunks_per_task`` (default: 1, more only beyond :data:`MAX_TASKS` missing chunks) sets
    the task size; ``on_record`` is called in the client with each chunk's status record as
    it arrives. Returns :func:`run_study_distributed`'s summary.
    """
    from distributed import as_completed

    t0 = time.perf_counter()
    out_dir = Path(out_dir if out_dir is not None else study.output_dir).resolve()
    address = client.scheduler.address
    prepared = engine.prepare_output(study, out_dir)
    plan = engine.plan_chunks(study)
    for line in prepared.problems:
        sys.stderr.write(f"warning: {line}\n")
    todo = sum(hi - lo for _, lo, hi in prepared.missing)
    groups = _groups(prepared.missing, chunks_per_task)
    n_workers = len(_wait_for_workers(client, address, worker_wait)) if groups else 0
    text, digest = study.to_toml(), study.content_hash()
    run_id = uuid.uuid4().hex[:8]
    pending = as_completed(loop=client.loop)
    for group in groups:
        pending.add(
            client.submit(
                run_chunks_task,
                text,
                digest,
                build_id(),
                group,
                str(out_dir),
                key=f"jaxvib-chunk-{group[0]:06d}-{run_id}",
                pure=False,
            )
        )
    bar = engine.Progress(todo, progress)
    seen: set[str] = set()
    failed, written, by_worker = 0, 0, {}
    try:
        for future in pending:
            try:
                records = future.result()
            except Exception as exc:
                raise ClusterError(
                    f"a task ({future.key}) failed on the cluster: {type(exc).__name__}: {exc}"
                ) from exc
            future.release()  # finished work is not re-run if its worker is lost later
            for record in records:
                failed += record["failed"]
                written += record["skipped"]
                by_worker[record["worker"]] = by_worker.get(record["worker"], 0) + 1
                seen.add(record["worker"])
                bar.update(record["rows"], f"{len(seen)} worker(s)")
                if on_record is not None:
                    on_record(record)
    except BaseException:  # an error, Ctrl-C or a stopping caller: drop the queued tasks
        client.cancel(list(pending.futures))
        raise
    finally:
        bar.close()
    # Every task of this run has finished, so a temporary part still here was left by a worker
    # killed mid-write (its chunk was recomputed elsewhere): remove it, as a local resume would.
    stale = store.remove_temporaries(out_dir)
    manifest = engine.finalize(study, out_dir)
    if groups and not manifest["complete"]:
        lost = sorted(set(range(len(plan))) - {int(c) for c in manifest["chunks_done"]})
        raise ClusterError(
            f"{out_dir}: chunks {lost[:10]} have no valid part after every task finished; "
            "run again to compute them"
        )
    return engine.run_summary(
        out_dir,
        plan,
        prepared,
        manifest,
        failed=failed,
        seconds=time.perf_counter() - t0,
        scheduler=address,
        workers=n_workers,
        tasks=len(groups),
        chunks_by_worker=by_worker,
        found_written=written,
        removed_after=stale,
    )


def run_study_distributed(
    study,
    out_dir: Path | str | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    chunks_per_task: int | None = None,
    connect_timeout: float = CONNECT_TIMEOUT_S,
    single_thread_xla: bool = True,
    on_record: Callable[[dict], None] | None = None,
) -> dict:
    """Run (or resume) ``study`` into ``out_dir`` on Dask: the same rows as the local engine.

    Give exactly one of ``workers=N`` (start a loopback ``LocalCluster`` of N one-thread
    worker processes, closed at the end; 0: one per core) or
    ``scheduler="tcp://host:8786"`` (use an existing cluster; its workers must see
    ``out_dir`` at the same path). ``connect_timeout`` (s)
    bounds the wait for a scheduler that does not answer.

    Returns ``{"out_dir", "n_chunks", "computed", "skipped", "failed", "problems", "removed",
    "complete", "seconds", "samples_per_s"}`` as :func:`jaxvib.engine.run_study` does, plus
    ``"scheduler"`` (address), ``"workers"`` (count at the start), ``"tasks"``,
    ``"chunks_by_worker"`` (address -> chunks reported) and ``"found_written"`` (chunks a task
    found already written, e.g. re-run after a lost worker). Raises :class:`ClusterError`.
    """
    with open_client(
        workers=workers,
        scheduler=scheduler,
        connect_timeout=connect_timeout,
        single_thread_xla=single_thread_xla,
    ) as client:
        return run_on_client(
            client,
            study,
            out_dir,
            progress=progress,
            chunks_per_task=chunks_per_task,
            on_record=on_record,
        )
