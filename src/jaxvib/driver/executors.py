"""Where a study's chunks are computed: in this process, in a pool of local processes, or
on Dask. Each executor's ``run(study, out_dir, chunks)`` yields one record per chunk once
its part is written; :func:`jaxvib.driver.run_study` drives any of them.

:func:`choose` picks one: Dask when asked (``workers``/``scheduler``), else in-process when
this process has one JAX CPU device per core (the default: the batch is split over them), else
the process pool for studies big enough to pay its start-up (:data:`POOL_MIN_SAMPLES`, >= 2
usable cores), else in-process.
"""

from __future__ import annotations

from jaxvib.driver.chunk import ExecutorError, cpu_cores, local_devices
from jaxvib.driver.local import InProcess
from jaxvib.driver.pool import ProcessPool

# With one CPU device per core the in-process run uses the cores itself and beat the pool at
# 1e5 samples with gradients on 2 cores (22.8 s, 644 MB against 25.3 s, 252 MB + 2 x 656 MB
# workers: each worker compiles on its own). With one device (JAXVIB_CPU_DEVICES=1, or JAX
# started before jaxvib) studies at least this big use the pool: each worker pays a spawn,
# the jax import and its own compilation, repaid after ~50k samples (benchmarks/workers.py).
POOL_MIN_SAMPLES = 65536
EXECUTORS = ("auto", "inprocess", "pool", "dask")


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


__all__ = ["EXECUTORS", "ExecutorError", "InProcess", "POOL_MIN_SAMPLES", "ProcessPool", "choose"]
