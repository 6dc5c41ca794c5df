"""One study run: :func:`run_study` (``run.py``) plans the chunks, hands the missing ones to
an executor (``executors.py``: the :class:`Executor` protocol and the choice among in-process
``local.py``, a process pool ``pool.py`` and Dask ``dask.py``) and returns a
:class:`RunResult`; ``chunk.py`` computes and writes one chunk, the same in every executor;
``spec.py`` builds the store's view of the study."""

from jaxvib.driver.executors import Executor
from jaxvib.driver.run import RunResult, run_study

__all__ = ["Executor", "RunResult", "run_study"]
