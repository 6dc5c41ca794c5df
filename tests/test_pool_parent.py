"""Pool workers write nothing once their parent or its run is gone (issue 28 G8): the kernel
kills them with their parent (Linux), a part is committed only while the parent's run holds
the lock, and a SIGTERM to the parent stops the workers without "leaked semaphore objects"
(slow: a pool compiles the study in each worker). Kill -9 of the parent:
test_pool_faults.py."""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time
from pathlib import Path

import pytest
from test_pool_faults import _alive, _children, _tracker, start_pool_run

from jaxvib import store
from jaxvib.store.atomic import write_bytes

LINUX = sys.platform.startswith("linux") and Path("/proc").is_dir()


def test_a_refusing_guard_commits_nothing_and_leaves_no_temporary(tmp_path):
    def refuse():
        raise RuntimeError("the run has ended")

    with pytest.raises(RuntimeError, match="the run has ended"):
        write_bytes(tmp_path / "part-000000.parquet", b"rows", guard=refuse)
    assert list(tmp_path.iterdir()) == []
    write_bytes(tmp_path / "part-000000.parquet", b"rows", guard=lambda: None)
    assert (tmp_path / "part-000000.parquet").read_bytes() == b"rows"


def _death_signal(queue) -> None:
    """In a spawned child: ask for the death signal as a pool worker does, report it."""
    import ctypes

    from jaxvib.driver.pool import _exit_with_parent

    _exit_with_parent(os.getppid())
    value = ctypes.c_int(-1)
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(2, ctypes.byref(value), 0, 0, 0)  # PR_GET_PDEATHSIG
    queue.put(value.value)


@pytest.mark.skipif(not LINUX, reason="PR_SET_PDEATHSIG is Linux's")
def test_a_worker_asks_the_kernel_to_kill_it_with_its_parent():
    context = multiprocessing.get_context("spawn")
    queue = context.SimpleQueue()
    child = context.Process(target=_death_signal, args=(queue,))
    child.start()
    child.join(60)
    assert queue.get() == signal.SIGKILL


def test_a_worker_commits_only_while_its_parents_run_holds_the_lock(monkeypatch):
    """The guard a worker calls just before each rename: the parent's flag, cleared before
    the parent lets the lock go (an interrupted or abandoned run), refuses the commit."""
    from jaxvib.driver import pool

    running = multiprocessing.get_context("spawn").RawValue("b", 1)
    monkeypatch.setattr(pool, "_PARENT", os.getppid())
    monkeypatch.setattr(pool, "_RUNNING", running)
    pool._commit_guard()  # the run holds the lock: the part may land
    running.value = 0
    with pytest.raises(pool.CommitRefused, match="has ended; part discarded"):
        pool._commit_guard()


@pytest.mark.slow
@pytest.mark.timeout(400)
@pytest.mark.skipif(not LINUX, reason="reads the process table from /proc")
def test_sigterm_to_a_pool_parent_stops_its_workers_and_leaks_nothing(tmp_path):
    parent, out = start_pool_run(tmp_path, processes=2)
    try:
        workers = {p for p in _children(parent.pid) if not _tracker(p)}
        parent.send_signal(signal.SIGTERM)
        _, err = parent.communicate(timeout=60)
    finally:
        if parent.poll() is None:
            parent.kill()
    assert parent.returncode == 128 + signal.SIGTERM, err.decode()
    assert "leaked semaphore" not in err.decode() and "Traceback" not in err.decode()
    assert not any(_alive(pid) for pid in workers)
    parts = set(store.part_files(out))
    time.sleep(0.5)
    assert set(store.part_files(out)) == parts  # nothing written after the parent ended
