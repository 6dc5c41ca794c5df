"""Where a study's chunks are computed: in this process, in a pool of local processes, or
on Dask. Every executor is an :class:`Executor`: its ``run(study, out_dir, chunks)`` yields
one :class:`~jaxvib.store.ChunkRecord` per chunk once its part is written;
:func:`jaxvib.driver.run_study` drives any of them through that protocol alone.

:func:`choose` picks one: Dask when asked (``workers``/``scheduler``), else in-process when
this process has one JAX CPU device per core (the default: the batch is split over them), else
the process pool for studies big enough to pay its start-up (:data:`POOL_MIN_SAMPLES`, >= 2
usable cores), else in-process.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from jaxvib.driver.chunk import ExecutorError
from jaxvib.driver.local import InProcess
from jaxvib.driver.pool import ProcessPool
from jaxvib.jaxsetup import cpu_cores
from jaxvib.store import ChunkRecord
from jaxvib.study import Study

if TYPE_CHECKING:
    from jaxvib.driver.dask import ClusterUse

# Below this many samples a pool's start-up (a spawn, the jax import and a compilation per
# worker) costs more than it saves over one process on a single device.
POOL_MIN_SAMPLES = 65536
EXECUTORS = ("auto", "inprocess", "pool", "dask")


@runtime_checkable
class Executor(Protocol):
    """What :func:`jaxvib.driver.run_study` needs of an executor.

    ``run`` computes and writes the parts of ``chunks`` [(chunk, start, stop)] into
    ``out_dir`` and yields each one's record as it lands (in any order); ``compilations``
    counts the evaluator compilations this executor caused (0 where they happen elsewhere);
    ``cluster`` is the Dask cluster of the last run (None for a local executor); ``close``
    releases its processes (a no-op for the in-process executor).
    """

    def describe(self) -> str: ...

    @property
    def compilations(self) -> int: ...

    def cluster(self) -> ClusterUse | None: ...

    def run(
        self, study: Study, out_dir: Path, chunks: Sequence[tuple[int, int, int]]
    ) -> Iterator[ChunkRecord]: ...

    def close(self) -> None: ...


def local_devices() -> int:
    """JAX devices this process computes on (one CPU device per core unless told otherwise:
    see :mod:`jaxvib.jaxsetup`)."""
    import jax  # only when choosing among local executors: jax starts with the computation

    return jax.local_device_count()


# the longest wait for a Dask scheduler to answer: a bound a person may still mean (an hour),
# so that no value (1e308, inf) makes a run wait without end
MAX_CONNECT_TIMEOUT_S = 3600.0
_OPTION_NAMES = {"executor": "executor", "processes": "processes", "workers": "workers",
                 "scheduler": "scheduler", "connect_timeout": "connect_timeout"}  # fmt: skip


def check_options(
    executor="auto",
    *,
    processes=None,
    workers=None,
    scheduler=None,
    connect_timeout=None,
    names: dict[str, str] | None = None,
) -> None:
    """Refuse (:class:`ExecutorError`, one line naming the option and its value) a choice of
    executor that :func:`choose` would refuse, before a run opens (and so writes) its
    directory; ``names`` maps each keyword to the name the caller knows it by (``--processes``).
    """
    say = {**_OPTION_NAMES, **(names or {})}
    if isinstance(executor, str) and executor not in EXECUTORS:
        raise ExecutorError(
            f"{say['executor']}: unknown executor {executor!r}; known: {', '.join(EXECUTORS)}"
        )
    for key, value, low in (("processes", processes, 1), ("workers", workers, 0)):
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            extra = " (0: one per core)" if key == "workers" else ""
            raise ExecutorError(f"{say[key]} must be an integer >= {low}{extra}; got {value!r}")
    if workers is not None and scheduler is not None:
        raise ExecutorError(f"give {say['workers']} or {say['scheduler']}, not both")
    if connect_timeout is not None and not (
        isinstance(connect_timeout, int | float)
        and 0 < connect_timeout <= MAX_CONNECT_TIMEOUT_S  # NaN and inf fail too
    ):
        raise ExecutorError(
            f"{say['connect_timeout']} must be a number of seconds in (0, "
            f"{MAX_CONNECT_TIMEOUT_S:g}]; got {connect_timeout!r}"
        )


def choose(
    executor: str = "auto",
    *,
    n_todo: int = 0,
    processes: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    connect_timeout: float | None = None,
    evaluator=None,
) -> Executor:
    """An executor instance for a run with ``n_todo`` samples to compute."""
    if executor not in EXECUTORS:
        raise ExecutorError(f"unknown executor {executor!r}; known: {', '.join(EXECUTORS)}")
    if workers is not None or scheduler is not None or executor == "dask":
        from jaxvib.driver.dask import DaskExecutor  # optional dependency, import late

        kwargs = {} if connect_timeout is None else {"connect_timeout": connect_timeout}
        return DaskExecutor(workers=workers, scheduler=scheduler, **kwargs)
    cores = cpu_cores()
    if processes is not None and processes < 1:
        raise ExecutorError(f"processes must be >= 1; got {processes}")
    if executor == "pool":
        return ProcessPool(processes or cores)
    if executor == "auto" and (processes or 0) > 1:
        return ProcessPool(processes)
    big = n_todo >= POOL_MIN_SAMPLES and cores >= 2
    if executor == "auto" and processes is None and big and local_devices() < cores:
        return ProcessPool(cores)
    return InProcess(evaluator)


__all__ = [
    "EXECUTORS", "Executor", "ExecutorError", "InProcess", "MAX_CONNECT_TIMEOUT_S",
    "POOL_MIN_SAMPLES", "ProcessPool", "check_options", "choose",
]  # fmt: skip
