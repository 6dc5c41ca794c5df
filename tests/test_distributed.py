"""The Dask executor: the same rows as in-process on a 2-worker loopback cluster, a worker
killed mid-run loses nothing, a stopped client resumes, a dead or silent scheduler address
fails within the connect timeout with a clear error.

One LocalCluster (2 one-thread worker processes, spawn, loopback) serves the whole module and
one study is used throughout, so each worker compiles the study's evaluator once (cached by
study hash). The worker-kill test runs last: the nanny restarts the killed worker, which would
have to compile again.
"""

from __future__ import annotations

import os
import shutil
import socket

import pandas as pd
import pytest
import typer
from studies import THREE_INPUTS

from jaxvib import store
from jaxvib.driver import dask as jd
from jaxvib.driver import run_study
from jaxvib.study import parse_study_text

# 3 inputs, plain Monte Carlo, 4 frequencies, gradients on: 8 chunks of 500.
STUDY_TEXT = (
    """
[study]
design = "mc"
n_samples = 4000
seed = 11
chunk_size = 500
output_dir = "unused"
[outputs]
n_frequencies = 4
gradients = true
"""
    + THREE_INPUTS
)
N_CHUNKS = 8

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]


def frame(out_dir) -> pd.DataFrame:
    df = store.read_results(out_dir)
    df["mlrf_label"] = df["mlrf_label"].astype(str)
    df["status"] = df["status"].astype(str)
    return df


def leftovers(out_dir) -> list[str]:
    return sorted(p.name for p in out_dir.rglob("*") if p.name.endswith((".tmp", ".bad")))


@pytest.fixture(scope="module")
def study():
    return parse_study_text(STUDY_TEXT, source="test_distributed.py")


@pytest.fixture(scope="module")
def local_rows(study, tmp_path_factory):
    """The in-process rows: the reference every distributed run must equal."""
    out = tmp_path_factory.mktemp("local") / "run"
    info = run_study(study, out, executor="inprocess")
    assert info.complete
    return frame(out)


@pytest.fixture(scope="module")
def cluster():
    with jd.local_cluster(2) as cluster:
        yield cluster


@pytest.fixture(scope="module")
def executor(cluster):
    ex = jd.DaskExecutor(scheduler=cluster.scheduler_address, connect_timeout=30)
    ex.client.wait_for_workers(2, timeout=120)
    yield ex
    ex.close()


@pytest.fixture(scope="module")
def distributed_run(study, executor, tmp_path_factory):
    out = tmp_path_factory.mktemp("dist") / "run"
    info = run_study(study, out, executor=executor)
    return out, info


def test_two_workers_give_the_local_rows(study, local_rows, distributed_run):
    out, info = distributed_run
    assert info.complete and info.computed == N_CHUNKS and info.skipped == 0
    assert info.cluster.workers == 2 and info.cluster.tasks == N_CHUNKS
    assert sum(info.chunks_by_worker.values()) == N_CHUNKS
    rows = frame(out)
    assert len(rows) == study.n_samples
    pd.testing.assert_frame_equal(rows, local_rows, check_exact=True)
    assert set(store.part_files(out)) == set(range(N_CHUNKS))
    manifest = store.read_manifest(out)
    assert manifest["complete"] and manifest["study_hash"] == study.content_hash()
    assert leftovers(out) == []


def test_run_through_the_scheduler_address(study, cluster, local_rows, distributed_run, tmp_path):
    """The driver on an existing scheduler (it opens and closes its client); a rerun
    computes nothing."""
    out = tmp_path / "run"
    shutil.copytree(distributed_run[0], out)
    for chunk in (1, 6):
        (out / store.part_name(chunk)).unlink()
    kept = {c: p.stat().st_mtime_ns for c, p in store.part_files(out).items()}
    info = run_study(study, out, scheduler=cluster.scheduler_address)
    assert info.computed == 2 and info.skipped == N_CHUNKS - 2 and info.complete
    assert {c: p.stat().st_mtime_ns for c, p in store.part_files(out).items() if c in kept} == kept
    pd.testing.assert_frame_equal(frame(out), local_rows, check_exact=True)
    again = run_study(study, out, scheduler=cluster.scheduler_address)
    assert again.computed == 0 and again.complete


class _Stop(Exception):
    pass


def test_resume_after_the_client_stops(study, executor, local_rows, tmp_path):
    out = tmp_path / "run"
    seen = []

    def stop_after_two(record, done, total):
        seen.append(record.chunk)
        if len(seen) == 2:
            raise _Stop

    with pytest.raises(_Stop):
        run_study(study, out, executor=executor, progress=stop_after_two)
    manifest = store.read_manifest(out)
    assert manifest is not None and not manifest["complete"]
    reported = {c: (out / store.part_name(c)).stat().st_mtime_ns for c in seen}
    info = run_study(study, out, executor=executor)
    assert info.skipped >= 2 and info.computed + info.skipped == N_CHUNKS
    assert info.computed >= 1 and info.complete
    assert {c: (out / store.part_name(c)).stat().st_mtime_ns for c in seen} == reported
    rows = frame(out)
    assert rows["sample_id"].is_unique and len(rows) == study.n_samples
    pd.testing.assert_frame_equal(rows, local_rows, check_exact=True)
    # a task already running when the client stopped may still write its part, which no
    # manifest line vouches for: the resumed run sets it aside by name and recomputes it; a
    # reported chunk is never among them
    bad = [n for n in leftovers(out) if n.endswith(".bad")]
    assert not {n.removesuffix(".bad") for n in bad} & {store.part_name(c) for c in seen}
    assert all(any(n.removesuffix(".bad") in line for line in info.problems) for n in bad)


def test_a_different_study_is_refused_as_locally(study, executor, distributed_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(distributed_run[0], out)
    with pytest.raises(store.StoreError, match="different study"):
        run_study(study.replace(seed=12), out, executor=executor)


def test_a_corrupt_part_is_set_aside_and_recomputed(
    study, executor, local_rows, distributed_run, tmp_path
):
    out = tmp_path / "run"
    shutil.copytree(distributed_run[0], out)
    path = out / store.part_name(3)
    path.write_bytes(path.read_bytes()[:-100])
    info = run_study(study, out, executor=executor)
    assert info.computed == 1 and len(info.problems) == 1
    assert leftovers(out) == [f"{store.part_name(3)}.bad"]
    pd.testing.assert_frame_equal(frame(out), local_rows, check_exact=True)


def test_several_chunks_per_task(study, cluster, local_rows, tmp_path):
    ex = jd.DaskExecutor(scheduler=cluster.scheduler_address, chunks_per_task=3)
    try:
        info = run_study(study, tmp_path / "run", executor=ex)
    finally:
        ex.close()
    assert info.cluster.tasks == 3 and info.complete  # chunks 0-2, 3-5, 6-7
    pd.testing.assert_frame_equal(frame(tmp_path / "run"), local_rows, check_exact=True)


def test_a_task_failing_on_a_worker_is_reported(study, executor, tmp_path, monkeypatch):
    """A worker whose jaxvib version differs from the client's refuses; the client says so."""
    from jaxvib import _version

    monkeypatch.setattr(_version, "__version__", "0.0.0+client")
    with pytest.raises(jd.ClusterError, match=r"runs jaxvib .*, the client 0\.0\.0\+client \(code"):
        run_study(study, tmp_path / "run", executor=executor)
    assert store.part_files(tmp_path / "run") == {}


def test_task_refuses_other_rows_or_an_unseen_directory(study, tmp_path):
    """The worker-side checks, called directly (before anything is compiled)."""
    text, digest = study.to_toml(), study.content_hash()
    with pytest.raises(jd.ClusterError, match="cannot see .*manifest.*shared"):
        jd.run_chunks_task(text, digest, jd.build_id(), [(0, 0, 500)], str(tmp_path / "nowhere"))
    with pytest.raises(jd.ExecutorError, match="computes study hash"):
        jd.run_chunks_task(text, "0" * 64, jd.build_id(), [(0, 0, 500)], str(tmp_path))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(30)
def test_a_scheduler_that_does_not_answer_fails_fast(study, tmp_path):
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(jd.ClusterError, match=r"no Dask scheduler answers at .*127\.0\.0\.1"):
        run_study(study, tmp_path / "run", scheduler=address, connect_timeout=2)
    assert not (tmp_path / "run").exists()  # nothing was prepared


def test_workers_or_scheduler_exactly_one(tmp_path):
    with pytest.raises(jd.ClusterError, match="exactly one"):
        jd.DaskExecutor(workers=2, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(jd.ClusterError, match="exactly one"):
        jd.DaskExecutor()


def test_cli_run_on_the_scheduler(cluster, local_rows, tmp_path):
    from typer.testing import CliRunner

    from jaxvib.cli.run import register

    app = typer.Typer()
    register(app)

    path, out = tmp_path / "study.toml", tmp_path / "run"
    path.write_text(STUDY_TEXT)
    args = ["run", str(path), "--out", str(out), "--scheduler", cluster.scheduler_address]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "4000/4000" in result.output and "\r" not in result.output  # the bar, printed once
    assert f"on 2 Dask worker(s) at {cluster.scheduler_address}" in result.output
    pd.testing.assert_frame_equal(frame(out), local_rows, check_exact=True)


@pytest.mark.timeout(30)
def test_cli_dead_scheduler_is_a_one_line_error(tmp_path):
    from typer.testing import CliRunner

    from jaxvib.cli.run import register

    app = typer.Typer()
    register(app)

    address = f"tcp://127.0.0.1:{_free_port()}"
    result = CliRunner().invoke(app, ["run", "--scheduler", address, "-o", str(tmp_path / "r")])
    assert result.exit_code == 2
    assert f"error: no Dask scheduler answers at '{address}'" in result.output
    assert "Traceback" not in result.output


async def _exit_now():
    """Run on a worker: end its process at once, as a crash would (no cleanup)."""
    os._exit(1)


def test_a_killed_worker_loses_nothing(study, executor, local_rows, tmp_path):
    """Kill (os._exit) the worker that reported first, while the other chunks are pending."""
    out = tmp_path / "run"
    killed = []
    client = executor.client

    def kill_first_reporter(record, done, total):
        if not killed:
            killed.append(record.worker)
            client.run(_exit_now, workers=[record.worker], wait=False)

    info = run_study(study, out, executor=executor, progress=kill_first_reporter)
    assert len(killed) == 1 and info.complete and info.computed == N_CHUNKS
    gone = client.run_on_scheduler(lambda dask_scheduler: killed[0] not in dask_scheduler.workers)
    assert gone, f"worker {killed[0]} was not removed from the scheduler"
    rows = frame(out)
    assert rows["sample_id"].is_unique and len(rows) == study.n_samples
    pd.testing.assert_frame_equal(rows, local_rows, check_exact=True)
    assert set(store.part_files(out)) == set(range(N_CHUNKS))
    assert leftovers(out) == []


def test_the_local_cluster_serves_no_dashboard(cluster):
    """Item 11: dashboard_address=None still started distributed's HTTP server on :8787."""
    import urllib.error
    import urllib.request

    port = cluster.scheduler.http_server.port
    assert port != 8787
    for path in ("/status", "/info/main/workers.html", "/health"):
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=5)
        assert err.value.code == 404


def test_the_local_clusters_workers_sample_no_stacks(executor, distributed_run):
    """The workers' statistical profiler (every thread's stack every 10 ms, for a dashboard a
    local run does not serve) is off in jaxvib's own local cluster: each worker says so, and
    its profile holds no samples after a run (``distributed_run``'s tasks)."""
    import dask

    assert distributed_run[1].complete

    enabled = executor.client.run(lambda: dask.config.get("distributed.worker.profile.enabled"))
    assert enabled and not any(enabled.values())  # a worker a test killed may be gone
    profile = executor.client.profile()
    assert profile["count"] == 0
