"""The run driver (in-process executor): batch evaluator vs scipy, no recompiles, chunk-size
invariance, resume, refusal of a different study, failed samples kept and flagged, gradients
vs differences."""

from __future__ import annotations

import pickle
import shutil

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import scipy.linalg
from studies import THREE_INPUTS
from synthetic_run import fake_outputs

from jaxvib import store
from jaxvib.core.assemble import mass_stiffness
from jaxvib.core.modal import mode_label
from jaxvib.driver import chunk, run_study
from jaxvib.driver.executors import InProcess
from jaxvib.driver.spec import part_spec
from jaxvib.evaluate import BatchEvaluator, EvaluatedRows
from jaxvib.models import HOWITZER
from jaxvib.report.summary import summarize_directory
from jaxvib.study import Study, parse_study_text

# The module compiles a batch evaluator (~5 s alone, more on a busy machine): the fast lane
# keeps the CLI's end-to-end run (test_cli_run.py) and the store tests without JAX.
pytestmark = pytest.mark.slow

# A cheap study: 3 inputs, plain Monte Carlo, 4 frequencies, no gradients; the wheel-hop
# preset in the paper formulation, whose labels and shares the checks below know.
STUDY_TEXT = (
    """
[study]
formulation = "paper"
rule = "paper-number"
design = "mc"
n_samples = 5000
seed = 7
chunk_size = 1000
output_dir = "unused"
[outputs]
n_frequencies = 4
gradients = false
"""
    + THREE_INPUTS
)


def frame(out_dir) -> pd.DataFrame:
    df = pd.read_parquet(out_dir)
    df["mlrf_label"] = df["mlrf_label"].astype(str)
    df["status"] = df["status"].astype(str)
    return df.sort_values("sample_id").reset_index(drop=True)


@pytest.fixture(scope="module")
def study():
    return parse_study_text(STUDY_TEXT, source="test_driver.py")


@pytest.fixture(scope="module")
def evaluator(study):
    return BatchEvaluator(study)


@pytest.fixture(scope="module")
def reference_run(study, evaluator, tmp_path_factory):
    """An uninterrupted run (chunk size 1000) that the resume tests copy and damage."""
    out = tmp_path_factory.mktemp("ref") / "run"
    info = run_study(study, out, executor=InProcess(evaluator))
    return out, info, frame(out)


def dead_temporary(name: str) -> str:
    """A temporary name of ``name`` written by a process of this host that has exited."""
    import subprocess
    import sys

    from jaxvib.store.atomic import host_tag

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return f".{name}.{host_tag()}.{proc.pid}.0badf00d.tmp"


def copy_run(reference_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(reference_run[0], out)
    return out


def test_evaluator_matches_scipy_eigh(study, evaluator):
    x = study.sample_inputs(10, 15)
    out = evaluator(x)
    model = HOWITZER
    for i in range(5):
        p = dict(study.parameters)
        for v in study.varied:
            for target, offset in v.targets.items():
                p[target] = x[v.name][i] + offset
        m, k = mass_stiffness(
            model, {n: jnp.float64(val) for n, val in p.items()}, formulation="paper"
        )
        m, k = np.asarray(m), np.asarray(k)
        lam, shapes = scipy.linalg.eigh(k, m)  # M-normalised columns
        f = np.sqrt(lam) / (2 * np.pi)
        # eigenvalues of a well-conditioned 23x23 pencil: agreement to ~1e-10 relative
        np.testing.assert_allclose(out["frequencies_hz"][i], f[:4], rtol=1e-8)
        j = out["mlrf_mode"][i]
        assert out["status"][i] == 0
        assert out["mlrf_hz"][i] == pytest.approx(f[j], rel=1e-8)
        shares = shapes[:, j] * (m @ shapes[:, j])
        if out["mlrf_label"][i].endswith("tyres hop"):
            # a nearly degenerate tyre cluster is named by its axle group: the group holds
            # most of the mode's energy whatever basis the eigensolver picked inside it
            group = {"front": "tF", "rear": ("tM", "tB"), "tyres": "t"}
            prefix = group[out["mlrf_label"][i].split()[0]]
            held = sum(
                s for d, s in zip(model.body_of_dof, shares, strict=True) if d.startswith(prefix)
            )
            assert held >= 0.5, (out["mlrf_label"][i], held)
            continue
        named = out["mlrf_label"][i].split(" + ")
        if len(named) == 1:
            assert named[0] == mode_label(model, shares)
        # The label names the DOF(s) with the largest kinetic-energy shares. The rear tyre
        # hops are nearly degenerate here (relative gaps ~1e-6, ~25 % share each), so which
        # of near-equal shares comes first depends on the eigensolver: compare shares, not
        # names, with a tolerance of 0.02 in share.
        index = {lab: d for d, lab in enumerate(model.dof_labels)}
        top = np.sort(shares)[::-1]
        for rank, lab in enumerate(named):
            assert shares[index[lab]] >= top[rank] - 0.02, (out["mlrf_label"][i], top[:4])


def test_any_batch_size_compiles_once(study, evaluator):
    x = study.sample_inputs(0, 2500)
    whole = evaluator(x)
    small = evaluator({k: v[:3] for k, v in x.items()})
    assert evaluator.compilations == 1  # 2500 = 1000 + 1000 + padded 500; 3 = padded 3
    np.testing.assert_array_equal(small["mlrf_hz"], whole["mlrf_hz"][:3])
    assert whole["frequencies_hz"].shape == (2500, 4)


def test_run_writes_every_row(study, reference_run):
    out, info, df = reference_run
    assert info.computed == 5 and info.complete and info.compilations == 1
    assert info.rows == 5000 and info.skipped == 0 and not info.resumed and info.cluster is None
    record = info.to_dict()  # the run's record as `jaxvib run --json` prints it
    assert record["out_dir"] == str(out) and record["n_chunks"] == 5 and record["failed"] == 0
    assert record["samples_per_s"] == pytest.approx(5000 / info.seconds)
    assert "scheduler" not in record and record["executor"] == "in-process"
    assert sorted(p.name for p in out.iterdir()) == [
        "_jaxvib",
        *[store.part_name(c) for c in range(5)],
    ]
    assert sorted(p.name for p in (out / "_jaxvib").iterdir()) == ["lock", "manifest.parquet"]
    assert (out / "_jaxvib" / "lock").stat().st_size == 0
    assert list(df.columns) == store.result_columns(part_spec(study))
    np.testing.assert_array_equal(df["sample_id"], np.arange(5000))
    x = study.sample_inputs(0, 5000)
    for name in study.varied_names:
        np.testing.assert_array_equal(df[name], x[name])
    assert (df["status"] == "ok").all() and np.isfinite(df["mlrf_hz"]).all()
    assert (df[[f"f{j}_hz" for j in range(1, 5)]].diff(axis=1).iloc[:, 1:] >= 0).all().all()


def test_chunk_size_does_not_change_rows(study, reference_run, tmp_path):
    other = study.replace(chunk_size=4096)
    run_study(other, tmp_path / "big", executor="inprocess")
    # bit-identical: the same samples by global id, independent per-sample solves
    pd.testing.assert_frame_equal(frame(tmp_path / "big"), reference_run[2], check_exact=True)


def test_resume_after_deleted_part(study, evaluator, reference_run, tmp_path):
    out = copy_run(reference_run, tmp_path)
    (out / store.part_name(3)).unlink()
    before = {c: p.stat().st_mtime_ns for c, p in store.part_files(out).items()}
    info = run_study(study, out, executor=InProcess(evaluator))
    assert info.computed == 1 and info.skipped == 4 and info.resumed and info.rows == 1000
    after = {c: p.stat().st_mtime_ns for c, p in store.part_files(out).items()}
    assert all(after[c] == t for c, t in before.items())  # written parts untouched
    pd.testing.assert_frame_equal(frame(out), reference_run[2], check_exact=True)


def test_resume_removes_leftover_temporary(study, evaluator, reference_run, tmp_path):
    out = copy_run(reference_run, tmp_path)
    # a killed writer leaves a half-written temporary and no part
    (out / store.part_name(2)).unlink()
    tmp = out / dead_temporary(store.part_name(2))
    tmp.write_bytes(b"PAR1 half a file")
    assert pd.read_parquet(out).shape[0] == 4000  # readers ignore the hidden temporary
    info = run_study(study, out, executor=InProcess(evaluator))
    assert info.removed == (tmp.name,) and info.computed == 1
    assert not tmp.exists()
    pd.testing.assert_frame_equal(frame(out), reference_run[2], check_exact=True)


def test_resume_after_truncated_part(study, evaluator, reference_run, tmp_path):
    out = copy_run(reference_run, tmp_path)
    part = out / store.part_name(1)
    size = part.stat().st_size
    with open(part, "r+b") as handle:
        handle.truncate(size // 2)
    info = run_study(study, out, executor=InProcess(evaluator))
    assert info.computed == 1
    assert len(info.problems) == 1 and info.problems[0].startswith("part-000001.parquet")
    assert "unreadable" in info.problems[0]
    assert (out / "_jaxvib/bad/part-000001.parquet.bad").stat().st_size == size // 2  # kept
    pd.testing.assert_frame_equal(frame(out), reference_run[2], check_exact=True)


@pytest.mark.parametrize("damage", ["rows", "sample_id", "metadata"])
def test_resume_after_inconsistent_part(study, evaluator, reference_run, tmp_path, damage):
    out = copy_run(reference_run, tmp_path)
    part = out / store.part_name(4)
    table = pq.read_table(part)
    meta = store.part_metadata(part_spec(study), 4, 4000, 5000)
    if damage == "rows":
        table = table.slice(0, 10)
    elif damage == "sample_id":
        ids = table.column("sample_id").to_numpy() + 1
        table = table.set_column(0, "sample_id", pa.array(ids))
    else:
        meta["start"] = "4001"
    store.write_part(out, 4, table, meta)
    info = run_study(study, out, executor=InProcess(evaluator))
    assert info.computed == 1 and "part-000004.parquet" in info.problems[0]
    assert {"rows": "rows", "sample_id": "sample_id", "metadata": "start"}[damage] in (
        info.problems[0]
    )
    pd.testing.assert_frame_equal(frame(out), reference_run[2], check_exact=True)


@pytest.mark.parametrize("change", [{"seed": 8}, {"n_frequencies": 3}, {"chunk_size": 500}])
def test_different_study_is_refused(study, reference_run, tmp_path, change):
    out = copy_run(reference_run, tmp_path)
    other = study.replace(**change)
    listing = sorted(p.name for p in out.iterdir())
    with pytest.raises(store.StoreError) as err:
        run_study(other, out, executor="inprocess")
    text = str(err.value)
    assert str(out) in text and study.content_hash()[:12] in text
    if other.content_hash() == study.content_hash():  # chunk_size: the same rows, other chunks
        assert "holds this study" in text and text.count(study.content_hash()[:12]) == 1
    else:
        assert "different study" in text and other.content_hash()[:12] in text
    assert sorted(p.name for p in out.iterdir()) == listing  # nothing touched


def test_run_chunk_is_idempotent(study, evaluator, reference_run, tmp_path):
    out = copy_run(reference_run, tmp_path)
    job = chunk.chunk_job(study, evaluator)
    record = chunk.run_chunk(job, 0, 0, 1000, out)
    assert record.skipped and record.rows == 1000 and record.failed == 0
    (out / store.part_name(0)).unlink()
    record = chunk.run_chunk(job, 0, 0, 1000, out)
    assert not record.skipped and (record.start, record.stop) == (0, 1000)
    info = run_study(study, out, executor=InProcess(evaluator))
    assert info.complete and info.computed == 0
    assert store.read_manifest(out)["chunks_done"]["4"] == 1000
    pd.testing.assert_frame_equal(frame(out), reference_run[2], check_exact=True)


def test_a_kept_in_process_executor_evaluates_each_study_with_its_own_rule(
    study, evaluator, tmp_path
):
    other = study.replace(rule="lowest", n_samples=16, chunk_size=16)
    run_study(other, tmp_path / "other", executor=InProcess(evaluator))
    fresh = BatchEvaluator(other)(other.sample_inputs(0, 16))
    np.testing.assert_array_equal(frame(tmp_path / "other")["mlrf_hz"], fresh["mlrf_hz"])
    assert not np.array_equal(fresh["mlrf_hz"], evaluator(other.sample_inputs(0, 16))["mlrf_hz"])


def test_failed_samples_are_kept_flagged_and_counted(study, evaluator, tmp_path, monkeypatch):
    # The study's validation refuses any distribution that can give a negative mass, so the
    # failures are injected below the engine: Study.sample_inputs is wrapped to give sample
    # 17 a negative cab mass (M not positive definite) and sample 1203 a NaN tyre stiffness
    # (M is fine, the eigensolve of K is not). Both must be kept, flagged and counted.
    real = Study.sample_inputs

    def injected(st, start, stop):
        x = {k: v.copy() for k, v in real(st, start, stop).items()}
        if start <= 17 < stop:
            x["m_dv"][17 - start] = -800.0
        if start <= 1203 < stop:
            x["K_t"][1203 - start] = np.nan
        return x

    monkeypatch.setattr(Study, "sample_inputs", injected)
    small = study.replace(n_samples=2000)
    info = run_study(small, tmp_path / "bad", executor=InProcess(evaluator))
    assert info.failed == 2
    df = frame(tmp_path / "bad")
    assert len(df) == 2000
    assert df.loc[17, "status"] == "mass_not_pd" and df.loc[1203, "status"] == "solve_failed"
    assert np.isnan(df.loc[[17, 1203], "mlrf_hz"]).all()
    assert df.loc[[17, 1203], "mlrf_mode"].isna().all()
    assert (df.drop(index=[17, 1203])["status"] == "ok").all()
    summary = summarize_directory(tmp_path / "bad").statistics
    assert summary.n == 2000 and summary.failed == 2
    assert summary.status_counts == {"mass_not_pd": 1, "ok": 1998, "solve_failed": 1}
    assert summary.excluded == {"mass_not_pd": 1, "solve_failed": 1}
    ok = df["status"] == "ok"
    assert summary.mlrf_mean_hz == pytest.approx(df.loc[ok, "mlrf_hz"].mean(), rel=1e-12)


def test_evaluated_rows_are_read_only_with_a_typed_gradient():
    rows = EvaluatedRows(
        {"mlrf_hz": np.array([1.0, 2.0]), "status": np.zeros(2, dtype=np.int8)},
        gradient=np.array([[1.0, 2.0], [3.0, 4.0]]),
        gradient_names=("a", "b"),
    )
    assert dict(rows).keys() == {"mlrf_hz", "status"} and rows.n_rows == 2
    np.testing.assert_array_equal(rows.gradient_of(["b", "a"]), [[2.0, 1.0], [4.0, 3.0]])
    with pytest.raises(ValueError, match="read-only"):
        rows["mlrf_hz"][0] = 5.0
    with pytest.raises(TypeError):
        rows["status"] = np.ones(2)
    with pytest.raises(KeyError, match="no gradient with respect to"):
        rows.gradient_of(["c"])
    with pytest.raises(ValueError, match="expected"):
        EvaluatedRows({"mlrf_hz": np.zeros(3)}, gradient=np.zeros((3, 1)), gradient_names=())
    again = pickle.loads(pickle.dumps(rows))  # a result pickles like any value
    assert again.gradient_names == ("a", "b") and list(again["mlrf_hz"]) == [1.0, 2.0]


def test_gradients_match_central_differences():
    study = parse_study_text(
        STUDY_TEXT.replace("gradients = false", "gradients = true").replace(
            "chunk_size = 1000", "chunk_size = 16"
        ),
        source="test_driver.py",
    )
    ev = BatchEvaluator(study)
    x0 = {k: float(v[0]) for k, v in study.sample_inputs(0, 1).items()}
    rel_steps = (2e-5, 1e-5)
    rows = [x0]
    for name in study.varied_names:
        for r in rel_steps:
            h = r * abs(x0[name])
            rows += [{**x0, name: x0[name] + h}, {**x0, name: x0[name] - h}]
    batch = {n: np.array([row[n] for row in rows]) for n in study.varied_names}
    out = ev(batch)
    assert out.gradient_names == study.varied_names and not any(k.startswith("grad") for k in out)
    assert len(set(out["mlrf_mode"])) == 1  # the same mode is selected at every step
    f, eps = out["mlrf_hz"], np.finfo(float).eps
    gradient = dict(zip(out.gradient_names, out.gradient[0], strict=True))
    for i, name in enumerate(study.varied_names):
        fds = []
        for j, r in enumerate(rel_steps):
            k = 1 + 4 * i + 2 * j
            fds.append((f[k] - f[k + 1]) / (2 * r * abs(x0[name])))
        # error estimate from two step sizes (the O(h^2) truncation shrinks 4x from h to h/2)
        # plus the round-off bound of the smaller step: a few eps * |f| / h
        truncation = abs(fds[0] - fds[1]) / 3
        roundoff = 8 * eps * abs(f[0]) / (rel_steps[1] * abs(x0[name]))
        assert abs(gradient[name] - fds[1]) <= 4 * (truncation + roundoff), name
    assert ev.compilations == 1


class _SyntheticEvaluator:
    """Rows of tests/synthetic_run.py for any study (every 7th mass_not_pd, every 11th not 7th
    mixed), with the evaluator's submit/finish: a run whose statuses are known, no JAX."""

    compilations = 0

    def __init__(self, study):
        self.study = study

    def submit(self, inputs):
        n = len(next(iter(inputs.values())))
        start = int(round(next(iter(inputs.values()))[0] / 10.0))  # synthetic inputs: id * 10
        return start, n

    def finish(self, handle):
        start, n = handle
        _, outputs, _ = fake_outputs(self.study, start, start + n)
        return EvaluatedRows(outputs)


def test_run_result_counts_mixed_rows_as_usable_not_failed(tmp_path, monkeypatch):
    """``RunResult.failed`` and a kept part's count are the rows that are not usable: a mixed
    row has its MLRF (statistics use it), so it is not a failure."""
    small = parse_study_text(STUDY_TEXT, source="test_driver.py").replace(
        n_samples=770, chunk_size=100
    )
    monkeypatch.setattr(Study, "sample_inputs", lambda st, lo, hi: fake_outputs(st, lo, hi)[0])
    info = run_study(small, tmp_path / "run", executor=InProcess(_SyntheticEvaluator(small)))
    ids = np.arange(770)
    mass_not_pd, mixed = ids % 7 == 0, (ids % 11 == 0) & (ids % 7 != 0)
    assert mixed.sum() > 0 and info.failed == mass_not_pd.sum() == 110
    df = frame(tmp_path / "run")
    assert (df["status"] == "mixed").sum() == mixed.sum()
    parts = store.part_files(tmp_path / "run")
    assert sum(store.count_failed(p) for p in parts.values()) == 110
