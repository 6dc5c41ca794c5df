"""Fault tests (issue 10.8), bounded in time: kill -9 at random moments then resume gives
the uninterrupted rows; two concurrent runs on one directory end with the lock refusing one
and every row exactly once; a silent scheduler times out. (Bit flips: test_store_integrity.)
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pandas as pd
import pytest
from studies import K_T_SOFT, M_DV

from jaxvib import store

STUDY_TEXT = (
    """
[study]
design = "mc"
n_samples = 3000
seed = 3
chunk_size = 250
output_dir = "unused"
[outputs]
n_frequencies = 3
gradients = false
"""
    + K_T_SOFT
    + M_DV
)
RUN = (
    "import sys; from jaxvib.driver import run_study; from jaxvib.study import load_study; "
    "info = run_study(load_study(sys.argv[1]), sys.argv[2], executor='inprocess'); "
    "print('complete', info.complete, flush=True)"
)


def start(study_file, out) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", RUN, str(study_file), str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def rows(out) -> pd.DataFrame:
    return store.read_results(out)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    base = tmp_path_factory.mktemp("faults")
    study_file = base / "study.toml"
    study_file.write_text(STUDY_TEXT)
    proc = start(study_file, base / "ref")
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    return study_file, rows(base / "ref")


@pytest.mark.slow
@pytest.mark.timeout(280)
def test_kill_9_at_random_moments_then_resume(reference, tmp_path):
    study_file, expected = reference
    out = tmp_path / "run"
    rng = np.random.default_rng(2026)
    kills = 0
    for _ in range(4):
        proc = start(study_file, out)
        try:  # the kill at a random moment, unless the run has ended by then (no idle wait)
            proc.communicate(timeout=float(rng.uniform(1.0, 7.0)))
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            kills += 1
            proc.communicate(timeout=60)
    proc = start(study_file, out)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    assert kills >= 1
    got = rows(out)
    assert got["sample_id"].is_unique
    pd.testing.assert_frame_equal(got, expected, check_exact=True)
    assert not list(out.glob(".*.tmp"))  # the dead writers' temporaries were removed
    assert store.read_manifest(out)["complete"]


@pytest.mark.slow
@pytest.mark.timeout(280)
def test_two_concurrent_runs_one_refused_rows_exactly_once(reference, tmp_path):
    # the reference study grown twenty times (mc rows are prefix-stable: its first 3000 rows
    # are the reference's), so the first run still holds the lock when the second arrives
    _, expected = reference
    study_file = tmp_path / "long.toml"
    study_file.write_text(STUDY_TEXT.replace("n_samples = 3000", "n_samples = 60000"))
    out = tmp_path / "run"
    first = start(study_file, out)
    deadline = time.monotonic() + 120
    while not (out / store.MANIFEST_NAME).exists():  # the first holds the lock by now
        assert time.monotonic() < deadline and first.poll() is None
        time.sleep(0.05)
    second = start(study_file, out)
    _, err2 = second.communicate(timeout=240)
    assert first.poll() is None, "the first run ended before the second was refused"
    _, err1 = first.communicate(timeout=240)
    assert first.returncode == 0, err1
    assert second.returncode != 0
    assert "another jaxvib run writes here" in err2 and f"PID {first.pid}" in err2
    got = rows(out)
    assert len(got) == 60000 and got["sample_id"].is_unique
    pd.testing.assert_frame_equal(got.iloc[:3000], expected, check_exact=True)


@pytest.mark.timeout(30)
@pytest.mark.slow
def test_a_silent_scheduler_times_out():
    pytest.importorskip("distributed")
    from jaxvib.driver import dask as jd

    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)
    accepted = []
    threading.Thread(
        target=lambda: [accepted.append(listener.accept()) for _ in range(8)], daemon=True
    ).start()
    address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    t0 = time.monotonic()
    with pytest.raises(jd.ClusterError, match="no connection and handshake completed in time"):
        jd.connect(address, timeout=1.5)
    assert time.monotonic() - t0 < 1.5 + 3.0
    assert accepted  # it did connect: the wait for the handshake was what timed out
    listener.close()


def test_missing_dask_gives_the_install_hint(monkeypatch):
    from jaxvib.driver import dask as jd

    monkeypatch.setattr(jd, "distributed", None)
    with pytest.raises(jd.ClusterError, match=r"pip install 'jaxvib\[dask\]'"):
        jd.DaskExecutor(workers=2)
