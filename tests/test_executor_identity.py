"""Rows are bit-identical whichever executor computes them (issue 21 item 1): in-process, a
process pool and Dask workers, on every input of the default study, in both formulations,
gradients on, with a short last chunk, and a directory started by one executor and resumed
by another. The workers once ran with other XLA flags than the parent and differed in the
last bits of the frame shares and gradients."""

from __future__ import annotations

import pandas as pd
import pytest

from jaxvib import store
from jaxvib.driver import run_study
from jaxvib.driver.executors import InProcess, ProcessPool
from jaxvib.study import default_study

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

# 300 designs in chunks of 128: two full chunks and a short last one of 44
N_SAMPLES, CHUNK = 300, 128


def _frame(out_dir) -> pd.DataFrame:
    df = store.read_results(out_dir)
    for name in ("mlrf_label", "status"):
        df[name] = df[name].astype(str)
    return df


@pytest.fixture(scope="module")
def dask_executor():
    """One local Dask worker for both formulations (it keeps each study's evaluator)."""
    try:
        import distributed  # noqa: F401 - the optional extra
    except ImportError:
        yield None
        return
    from jaxvib.driver.dask import DaskExecutor

    executor = DaskExecutor(workers=1)
    yield executor
    executor.close()


@pytest.mark.parametrize("formulation", ["absolute", "paper"])
def test_every_executor_gives_the_same_bits(formulation, dask_executor, tmp_path):
    from jaxvib.evaluate import BatchEvaluator

    base = default_study()
    study = base.replace(n_samples=N_SAMPLES, chunk_size=CHUNK, formulation=formulation)
    assert study.gradients and study.rule == base.rule
    local = InProcess(BatchEvaluator(study))
    assert run_study(study, tmp_path / "local", executor=local).complete
    reference = _frame(tmp_path / "local")
    assert len(reference) == N_SAMPLES and study.varied_names == base.varied_names

    pool = ProcessPool(1)
    try:
        assert run_study(study, tmp_path / "pool", executor=pool).complete
    finally:
        pool.close()
    pd.testing.assert_frame_equal(_frame(tmp_path / "pool"), reference, check_exact=True)

    # started by the pool, resumed in-process: one directory, two executors
    (tmp_path / "pool" / store.part_name(1)).unlink()
    assert run_study(study, tmp_path / "pool", executor=local).computed == 1
    pd.testing.assert_frame_equal(_frame(tmp_path / "pool"), reference, check_exact=True)

    if dask_executor is None:
        pytest.skip("Dask is not installed (pip install 'jaxvib[dask]'): in-process and pool only")
    assert run_study(study, tmp_path / "dask", executor=dask_executor).complete
    pd.testing.assert_frame_equal(_frame(tmp_path / "dask"), reference, check_exact=True)
