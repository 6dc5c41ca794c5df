"""The local process-pool executor: rows bit-identical to in-process (gradients on), the
automatic choice, and a pool reused across runs of one study."""

from __future__ import annotations

import pandas as pd
import pytest
from studies import THREE_INPUTS

from jaxvib import store
from jaxvib.driver import executors, run_study
from jaxvib.driver.executors import InProcess, ProcessPool
from jaxvib.study import parse_study_text

STUDY_TEXT = (
    """
[study]
design = "sobol"
n_samples = 2048
seed = 5
chunk_size = 256
output_dir = "unused"
[outputs]
n_frequencies = 4
gradients = true
"""
    + THREE_INPUTS
)


@pytest.fixture(scope="module")
def study():
    return parse_study_text(STUDY_TEXT, source="test_driver_pool.py")


def test_auto_choice(monkeypatch):
    monkeypatch.setattr(executors, "cpu_cores", lambda: 2)
    monkeypatch.setattr(executors, "local_devices", lambda: 2)  # one device per core
    big = executors.POOL_MIN_SAMPLES
    assert isinstance(executors.choose("auto", n_todo=100 * big), InProcess)
    assert executors.choose("auto", n_todo=big, processes=2).workers == 2
    monkeypatch.setattr(executors, "local_devices", lambda: 1)  # JAXVIB_CPU_DEVICES=1
    big, small = executors.POOL_MIN_SAMPLES, executors.POOL_MIN_SAMPLES - 1
    assert isinstance(executors.choose("auto", n_todo=big), ProcessPool)
    assert executors.choose("auto", n_todo=big).workers == 2
    assert isinstance(executors.choose("auto", n_todo=small), InProcess)
    assert isinstance(executors.choose("auto", n_todo=big, processes=1), InProcess)
    assert executors.choose("pool", n_todo=10, processes=3).workers == 3
    assert isinstance(executors.choose("inprocess", n_todo=big), InProcess)
    monkeypatch.setattr(executors, "cpu_cores", lambda: 1)
    assert isinstance(executors.choose("auto", n_todo=10 * big), InProcess)
    with pytest.raises(executors.ExecutorError, match="unknown executor"):
        executors.choose("threads")
    with pytest.raises(executors.ExecutorError, match="processes must be >= 1"):
        executors.choose("pool", processes=0)


def test_every_executor_satisfies_the_protocol():
    """run_study drives executors through executors.Executor alone: each one has it all."""
    from jaxvib.driver.dask import DaskExecutor

    assert isinstance(InProcess(), executors.Executor)
    pool = ProcessPool(1)  # no worker starts before a run
    assert isinstance(pool, executors.Executor) and pool.cluster() is None
    # a DaskExecutor connects when made: the class is checked on an instance never started
    assert isinstance(object.__new__(DaskExecutor), executors.Executor)
    assert not isinstance(object(), executors.Executor)


@pytest.mark.slow
@pytest.mark.timeout(280)
def test_pool_rows_are_bit_identical_to_in_process(study, tmp_path):
    local = run_study(study, tmp_path / "local", executor="inprocess")
    pool = ProcessPool(2)
    try:
        info = run_study(study, tmp_path / "pool", executor=pool)
        assert info.complete and info.computed == 8
        assert info.executor == "2 local worker process(es)"
        # a second run of the same study reuses the workers (no new compile)
        (tmp_path / "pool" / store.part_name(5)).unlink()
        again = run_study(study, tmp_path / "pool", executor=pool)
        assert again.computed == 1 and pool.compilations == 2
    finally:
        pool.close()
    assert local.complete
    a, b = store.read_results(tmp_path / "local"), store.read_results(tmp_path / "pool")
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert not list((tmp_path / "pool").glob(".*.tmp"))


def test_every_process_gets_the_same_xla_flags():
    """Workers inherit the environment, so jaxvib.configure() puts its XLA flags there (they
    are what makes pool and Dask bits equal in-process bits) unless JAX already started: then
    the environment stays as the running backend saw it. Importing jaxvib alone sets nothing."""
    import os
    import subprocess
    import sys

    import jaxvib

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    show = "import os; print(os.environ.get('XLA_FLAGS', ''))"
    bare = subprocess.run([sys.executable, "-c", f"import jaxvib; {show}"], env=env,
                          capture_output=True, text=True, check=True)  # fmt: skip
    assert bare.stdout.strip() == ""
    fresh = subprocess.run([sys.executable, "-c", f"import jaxvib; jaxvib.configure(); {show}"],
                           env=env, capture_output=True, text=True, check=True)  # fmt: skip
    assert fresh.stdout.strip() == jaxvib.XLA_FLAGS
    started = (
        "import jax; jax.numpy.zeros(1).block_until_ready(); import jaxvib; jaxvib.configure(); "
        + show
    )
    late = subprocess.run([sys.executable, "-c", started], env=env, capture_output=True,
                          text=True, check=True)  # fmt: skip
    assert late.stdout.strip() == ""
    jaxvib.configure()
    assert jaxvib.XLA_FLAGS in os.environ["XLA_FLAGS"]  # this test process: configured first
