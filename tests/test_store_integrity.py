"""Integrity of a results directory without JAX (made-up rows): verified reads (page
checksums, metadata, missing parts), every reader opens DIR, the writer lock, a refused run
writes nothing, a garbage manifest is rebuilt, growth of a prefix-stable study."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pandas as pd
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest
import typer

from jaxvib import store
from jaxvib.driver.spec import part_spec, run_spec
from jaxvib.status import Status
from jaxvib.study import default_study


@pytest.fixture(scope="module")
def study():
    return default_study().replace(n_samples=250, chunk_size=100, n_frequencies=3, design="mc")


def fake_table(study, start, stop):
    ids = np.arange(start, stop)
    status = np.zeros(stop - start, dtype=np.int8)
    status[::7] = Status.UNSTABLE
    outputs = {
        "mlrf_hz": np.where(status == 0, 5.0 + ids * 0.01, np.nan),
        "mlrf_mode": np.where(status == 0, 15, -1).astype(np.int32),
        "mlrf_label": np.array(["rear tyres hop"] * len(ids), dtype=object),
        "mlrf_frame_share": ids * 1e-3,
        "mlrf_gap": np.full(len(ids), 0.1),
        "mlrf_cluster": np.ones(len(ids), dtype=np.int8),
        "mlrf_mac": np.full(len(ids), np.nan),
        "mlrf_mac_margin": np.full(len(ids), np.nan),
        "status": status,
        "frequencies_hz": np.tile([1.0, 2.0, 3.0], (len(ids), 1)) + ids[:, None],
    }
    gradient = np.tile(ids[:, None] * 1e-3, (1, len(study.varied_names)))
    inputs = {n: ids * 10.0 + j for j, n in enumerate(study.varied_names)}
    return store.rows_table(part_spec(study), start, inputs, outputs, gradient)


def make_run(study, out, chunks=None):
    prepared = store.open_run(run_spec(study, out), out)
    for chunk, lo, hi in prepared.plan:
        if chunks is None or chunk in chunks:
            store.write_part(out, chunk, fake_table(study, lo, hi),
                             store.part_metadata(part_spec(study), chunk, lo, hi))  # fmt: skip
    store.finalize(prepared)
    prepared.close()
    return out


@pytest.fixture
def run(study, tmp_path):
    return make_run(study, tmp_path / "run")


def _data_offset(path):
    """An offset in the middle of the mlrf_hz column chunk (its pages' compressed bytes)."""
    col = pq.ParquetFile(path).metadata.row_group(0).column(7)
    start = col.dictionary_page_offset or col.data_page_offset
    return start + col.total_compressed_size // 2


def test_schema_and_nulls(study, run):
    schema = pq.read_schema(run / "part-000000.parquet")
    assert schema.names[: len(study.varied_names) + 1] == ["sample_id", *study.varied_names]
    assert str(schema.field("mlrf_cluster").type) == "int8"
    assert str(schema.field("status").type) == "dictionary<values=string, indices=int32, ordered=0>"
    table = pq.read_table(run / "part-000000.parquet")
    assert table.column("mlrf_mac").null_count == 100  # NaN from the evaluator -> null
    assert table.column("mlrf_hz").null_count == 15


def test_every_reader_opens_the_directory(study, run):
    n = study.n_samples
    assert len(pd.read_parquet(run)) == n
    assert ds.dataset(run, format="parquet").count_rows() == n
    try:
        import polars as pl
    except ImportError:
        pl = None
    if pl is not None:
        assert pl.read_parquet(run).height == n
    try:
        import duckdb
    except ImportError:
        duckdb = None
    if duckdb is not None:
        assert duckdb.sql(f"select count(*) from '{run}/*.parquet'").fetchall()[0][0] == n


def test_no_bit_flip_reads_as_other_data(study, run, tmp_path):
    """Every single-bit flip in a part is either refused by the verified reader or reads
    back exactly the original rows (a flip in footer statistics or padding); none changes
    a number silently."""
    path = run / "part-000001.parquet"
    original = store.read_results(run)
    data = path.read_bytes()
    rng = np.random.default_rng(5)
    detected = 0
    offsets = rng.integers(4, len(data) - 8, size=60)
    for offset in offsets:
        damaged = bytearray(data)
        damaged[offset] ^= 1 << int(rng.integers(8))
        path.write_bytes(bytes(damaged))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                frame = store.read_results(run)
        except store.DamagedError as exc:
            assert "part-000001.parquet" in str(exc)
            detected += 1
            continue
        pd.testing.assert_frame_equal(frame, original, check_exact=True)
    assert detected >= 0.8 * len(offsets)  # most bytes of a part are checksummed pages


def test_a_flipped_byte_is_detected_by_name(run):
    path = run / "part-000001.parquet"
    offset = _data_offset(path)
    with open(path, "r+b") as handle:
        handle.seek(offset)
        byte = handle.read(1)
        handle.seek(offset)
        handle.write(bytes([byte[0] ^ 0x10]))
    with pytest.raises(store.DamagedError, match="part-000001.parquet"):
        store.read_results(run)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = store.verify_results(run, on_damage="exclude")
        frame = store.read_results(run, on_damage="exclude")
    assert not res.complete and len(frame) == 150
    assert any("EXCLUDED damaged part part-000001.parquet" in str(w.message) for w in caught)


def test_missing_parts_make_it_incomplete(run):
    (run / "part-000000.parquet").unlink()
    (run / "part-000002.parquet").unlink()
    with pytest.warns(store.ResultsWarning, match=r"2 of 3 part\(s\) missing"):
        res = store.verify_results(run)
    with pytest.warns(store.ResultsWarning, match=r"2 of 3 part\(s\) missing"):
        frame = store.read_results(run)
    assert not res.complete and res.missing == (0, 2) and len(frame) == 100


def test_summary_cli_names_damage_and_exits_non_zero(run):
    from typer.testing import CliRunner

    from jaxvib.cli.run import register

    app = typer.Typer()
    register(app)

    path = run / "part-000002.parquet"
    data = bytearray(path.read_bytes())
    offset = _data_offset(path)
    data[offset : offset + 8] = b"\xff" * 8
    path.write_bytes(bytes(data))
    result = CliRunner().invoke(app, ["summary", str(run)])
    assert result.exit_code == 2 and "part-000002.parquet" in result.stderr
    result = CliRunner().invoke(app, ["summary", str(run), "--exclude-damaged", "--json"])
    assert result.exit_code == 1 and '"complete": false' in result.stdout
    assert "part-000002.parquet" in result.stderr


def test_summary_counts_only_ok_rows(study, run):
    from jaxvib.report.summary import summarize_directory

    summary = summarize_directory(run)
    s = summary.statistics
    assert (
        summary.complete and s.n == 250 and s.excluded == {"unstable": 15 + 15 + 8}
    )  # every 7th row of each part
    df = pd.read_parquet(run)
    ok = df["status"].astype(str) == "ok"
    assert s.mlrf_mean_hz == pytest.approx(df.loc[ok, "mlrf_hz"].mean(), rel=1e-12)


def test_a_second_writer_is_refused_naming_the_holder(study, run):
    holder = store.open_run(
        run_spec(study, run), run
    )  # flock is per open file: this process conflicts too
    try:
        listing = {p: p.stat().st_mtime_ns for p in run.rglob("*")}
        with pytest.raises(store.LockedError, match=rf"PID {os.getpid()} on host"):
            store.open_run(run_spec(study, run), run)
        with pytest.raises(store.LockedError, match="after waiting 0.5 s"):
            store.open_run(run_spec(study, run), run, wait=True, timeout=0.5)
        # every wait is bounded (issue 28 item 6): by default an hour, at most a week
        assert store.RunLock(run, wait=True).timeout == 3600.0
        with pytest.raises(ValueError, match=r"lock timeout must be in \[0, 604800\] s"):
            store.RunLock(run, wait=True, timeout=float("inf"))
        assert {p: p.stat().st_mtime_ns for p in run.rglob("*")} == listing
    finally:
        holder.close()
    store.open_run(run_spec(study, run), run).close()
    assert (run / "_jaxvib" / "lock").stat().st_size == 0  # polars skips the empty lock


def test_a_refused_run_writes_nothing(study, run, tmp_path):
    (run / store.MANIFEST_NAME).unlink()
    other = study.replace(seed=study.seed + 1)
    before = {p: p.stat().st_mtime_ns for p in run.rglob("*")}
    with pytest.raises(store.StoreError, match="different study"):
        store.open_run(run_spec(other, run), run)
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*")} == before
    prepared = store.open_run(run_spec(study, run), run)  # the original study still opens it
    assert prepared.done == {0: 100, 1: 100, 2: 50}
    prepared.close()


def test_a_garbage_manifest_is_rebuilt_from_the_parts(study, run):
    (run / store.MANIFEST_NAME).write_bytes(b"garbage, not parquet")
    prepared = store.open_run(run_spec(study, run), run)
    prepared.close()
    assert prepared.missing == [] and "rebuilding it from the parts" in prepared.notes[0]
    assert store.read_manifest(run)["study_hash"] == study.content_hash()


def test_growth_of_a_prefix_stable_study_keeps_the_full_parts(study, tmp_path):
    out = make_run(study, tmp_path / "grow")
    before = {c: p.stat().st_mtime_ns for c, p in store.part_files(out).items()}
    bigger = study.replace(n_samples=420)
    prepared = store.open_run(run_spec(bigger, out), out)
    prepared.close()
    assert "growing the study from 250 to 420" in prepared.notes[0]
    assert sorted(prepared.done) == [0, 1]  # full chunks kept
    assert [c for c, _, _ in prepared.missing] == [2, 3, 4]  # the old last chunk is redone
    assert {c: store.part_files(out)[c].stat().st_mtime_ns for c in (0, 1)} == {
        c: before[c] for c in (0, 1)
    }
    manifest = store.read_manifest(out)
    assert manifest["study_hash"] == bigger.content_hash() and manifest["n_samples"] == 420
    with pytest.raises(store.StoreError, match="refusing to shrink"):
        store.open_run(run_spec(study, out), out)


def test_lhs_cannot_grow(study, tmp_path):
    lhs = study.replace(design="lhs")
    out = make_run(lhs, tmp_path / "lhs")
    listing = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    with pytest.raises(store.StoreError, match="cannot grow this lhs study from 250 to 400"):
        store.open_run(run_spec(lhs.replace(n_samples=400), out), out)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == listing


def test_only_dead_temporaries_are_removed_at_start(study, run):
    from jaxvib.store.atomic import host_tag

    live = run / f".part-000001.parquet.{host_tag()}.{os.getppid()}.0123abcd.tmp"
    live.write_bytes(b"someone else's part in flight")
    store.open_run(run_spec(study, run), run).close()
    assert live.exists()
