"""One study run: :func:`run_study` (``run.py``) plans the chunks and hands the missing ones to
an executor (``executors.py`` chooses: in-process ``local.py``, a process pool ``pool.py``, or
Dask ``dask.py``); ``chunk.py`` computes and writes one chunk, the same in every executor."""

from jaxvib.driver.run import run_study

__all__ = ["run_study"]
