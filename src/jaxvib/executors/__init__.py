"""Where a study's chunks are computed: in this process, in a pool of local processes, or
on Dask. Each executor's ``run(study, out_dir, chunks)`` yields one record per chunk once
its part is written; :func:`jaxvib.driver.run_study` drives any of them.

:func:`choose` picks one: Dask when asked (``workers``/``scheduler``), else the process pool
for studies big enough to pay its start-up (:data:`POOL_MIN_SAMPLES`, >= 2 usable cores),
else in-process.
"""

from __future__ import annotations

from jaxvib.executors.chunk import cpu_cores
from jaxvib.executors.local import InProcess
from jaxvib.executors.pool import ProcessPool

# Studies at least this big use the pool by default. Each worker pays a spawn, the jax
# import and its own compilation (~3 s more than in-process on 2 quiet cores); with ~1.7x the
# in-process rate that is repaid after about 7 s of in-process work (~50k samples with
# gradients). Measured on a 2-core machine under load 6 from other jobs: 0.39x at 65536,
# 1.42x at 131072 (benchmarks/workers.py); to be re-measured on a quiet machine.
POOL_MIN_SAMPLES = 65536
EXECUTORS = ("auto", "inprocess", "pool", "dask")


class ExecutorError(ValueError):
    """An executor that cannot be used as asked; the message says why."""


def choose(
    executor: str = "auto",
    *,
    n_todo: int = 0,
    processes: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    connect_timeout: float | None = None,
    evaluator=None,
):
    """An executor instance for a run with ``n_todo`` samples to compute."""
    if executor not in EXECUTORS:
        raise ExecutorError(f"unknown executor {executor!r}; known: {', '.join(EXECUTORS)}")
    if workers is not None or scheduler is not None or executor == "dask":
        from jaxvib.executors.dask import DaskExecutor  # optional dependency, import late

        kwargs = {} if connect_timeout is None else {"connect_timeout": connect_timeout}
        return DaskExecutor(workers=workers, scheduler=scheduler, **kwargs)
    cores = cpu_cores()
    if processes is not None and processes < 1:
        raise ExecutorError(f"--processes must be >= 1; got {processes}")
    if executor == "pool":
        return ProcessPool(processes or cores)
    if executor == "auto" and (processes or 0) > 1:
        return ProcessPool(processes)
    if executor == "auto" and processes is None and cores >= 2 and n_todo >= POOL_MIN_SAMPLES:
        return ProcessPool(cores)
    return InProcess(evaluator)


__all__ = ["EXECUTORS", "ExecutorError", "InProcess", "POOL_MIN_SAMPLES", "ProcessPool", "choose"]
