"""The results directory: atomic parts, metadata round trip, manifest, study file, checks.

No JAX computation here: rows are built from made-up outputs with the store's table builder.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from jaxvib import __version__, store
from jaxvib.driver.spec import part_spec, run_spec
from jaxvib.status import STATUS_NAMES, Status
from jaxvib.study import default_study, parse_study_text


@pytest.fixture(scope="module")
def study():
    return default_study().replace(n_samples=250, chunk_size=100, n_frequencies=3)


def fake_table(study, start: int, stop: int):
    """Rows for sample ids start..stop-1 with made-up, recognisable outputs."""
    n = stop - start
    ids = np.arange(start, stop)
    inputs = {name: ids * 10.0 + j for j, name in enumerate(study.varied_names)}
    status = np.zeros(n, dtype=np.int8)
    status[::7] = Status.MASS_NOT_PD
    outputs = {
        "mlrf_hz": np.where(status == 0, ids * 0.01, np.nan),
        "mlrf_mode": np.where(status == 0, 15, -1).astype(np.int32),
        "mlrf_label": np.array(["tyre MR hop" if i % 2 else "" for i in ids], dtype=object),
        "status": status,
        "frequencies_hz": np.tile(np.array([1.0, 2.0, 3.0]), (n, 1)) + ids[:, None],
    }
    gradient = np.tile(ids[:, None] * 1e-3, (1, len(study.varied_names)))
    return store.rows_table(part_spec(study), start, inputs, outputs, gradient)


def write_chunk(study, out, chunk):
    _, lo, hi = store.plan_chunks(study.n_samples, study.chunk_size)[chunk]
    return store.write_part(
        out, chunk, fake_table(study, lo, hi), store.part_metadata(part_spec(study), chunk, lo, hi)
    )


@pytest.fixture
def filled(study, tmp_path):
    out = tmp_path / "run"
    prepared = store.open_run(run_spec(study, out), out)
    for chunk in range(3):
        write_chunk(study, out, chunk)
    store.finalize(prepared)
    prepared.close()
    return out


def test_plan_covers_every_sample_once(study):
    plan = store.plan_chunks(study.n_samples, study.chunk_size)
    assert plan == [(0, 0, 100), (1, 100, 200), (2, 200, 250)]


def test_metadata_round_trips(study, filled):
    meta = store.read_part_metadata(filled / "part-000002.parquet")
    assert meta == {
        "jaxvib_version": __version__,
        "jaxvib_code": store.code_fingerprint(),
        "model": "howitzer",
        "formulation": study.formulation,
        "rule": study.rule,
        "study_hash": study.content_hash(),
        "seed": str(study.seed),
        "chunk": "2",
        "start": "200",
        "stop": "250",
    }


def test_rows_round_trip_and_read_parquet_ignores_side_files(study, filled):
    (filled / ".part-000005.parquet.h.1.0123abcd.tmp").write_bytes(b"half a part")
    df = pd.read_parquet(filled)  # _jaxvib/ and .tmp must not break this
    assert len(df) == 250 and list(df.columns) == store.result_columns(part_spec(study))
    df = df.sort_values("sample_id").reset_index(drop=True)
    np.testing.assert_array_equal(df["sample_id"], np.arange(250))
    np.testing.assert_array_equal(df["K_S"], np.arange(250) * 10.0)
    assert df["f3_hz"].iloc[17] == 17 + 3.0
    assert str(df["status"].iloc[0]) == "mass_not_pd" and str(df["status"].iloc[1]) == "ok"
    # mode numbers are stored 1-based, as every table prints them; no mode is a null
    assert pd.isna(df["mlrf_mode"].iloc[0]) and np.isnan(df["mlrf_hz"].iloc[0])
    assert df["mlrf_mode"].iloc[1] == 16
    assert str(df["mlrf_label"].iloc[1]) == "tyre MR hop"
    assert pq.read_schema(filled / "part-000000.parquet").field("mlrf_label").type.value_type == (
        "string"
    )
    frame = store.read_results(filled, columns=["sample_id", "status"])
    assert list(frame.columns) == ["sample_id", "status"] and len(frame) == 250


def test_rows_table_matches_pyarrows_own_conversion(study):
    """The columns built from their buffers equal pyarrow's own conversion of the same arrays
    (``pa.array``: NaN as null, a masked mode, ``dictionary_encode``'s first-seen order)."""
    ids = np.arange(100, 200)
    inputs = {name: ids * 10.0 + j for j, name in enumerate(study.varied_names)}
    status = np.where(ids % 3 == 0, Status.MIXED, Status.OK).astype(np.int8)
    status[::7] = Status.MASS_NOT_PD
    labels = np.array(["", "tyre MR hop", "frame pitch"], dtype=object)[ids % 3]
    outputs = {
        "mlrf_hz": np.where(status == Status.MASS_NOT_PD, np.nan, ids * 0.01),
        "mlrf_mode": np.where(status == Status.MASS_NOT_PD, -1, ids % 23).astype(np.int32),
        "mlrf_label": labels,
        "mlrf_cluster": (ids % 3 + 1).astype(np.int32),
        "status": status,
        "frequencies_hz": np.tile(np.array([1.0, np.nan, 3.0]), (100, 1)),
    }
    gradient = np.tile(ids[:, None] * 1e-3, (1, len(study.varied_names)))
    table = store.rows_table(part_spec(study), 100, inputs, outputs, gradient)
    mode = outputs["mlrf_mode"]
    names = np.array([STATUS_NAMES[s] for s in status], dtype=object)
    want = {
        "sample_id": pa.array(ids, type=pa.int64()),
        "mlrf_hz": pa.array(outputs["mlrf_hz"], from_pandas=True),
        "mlrf_mode": pa.array(mode + 1, type=pa.int32(), mask=mode < 0),
        "mlrf_label": pa.array(labels, type=pa.string()).dictionary_encode(),
        "mlrf_cluster": pa.array(outputs["mlrf_cluster"].astype(np.int8)),
        "mlrf_gap": pa.nulls(100, type=pa.float64()),
        "f2_hz": pa.nulls(100, type=pa.float64()),
        "status": pa.array(names, type=pa.string()).dictionary_encode(),
    }
    for name, column in want.items():
        assert table[name].combine_chunks().equals(column), name
    assert table["mlrf_label"].combine_chunks().dictionary.to_pylist() == [
        "tyre MR hop", "frame pitch", "",
    ]  # fmt: skip


def test_floats_are_written_without_a_dictionary_page(filled):
    """A float column's values are nearly all distinct: it is plain-encoded, the labels and
    statuses dictionary-encoded."""
    meta = pq.ParquetFile(filled / "part-000000.parquet").metadata.row_group(0)
    encodings = {
        meta.column(i).path_in_schema: meta.column(i).encodings for i in range(meta.num_columns)
    }
    assert "RLE_DICTIONARY" not in encodings["mlrf_hz"]
    assert "RLE_DICTIONARY" in encodings["mlrf_label"] and "RLE_DICTIONARY" in encodings["status"]


def test_manifest_and_study_file(study, filled):
    manifest = store.write_manifest(
        filled, run_spec(study, filled), {0: 100, 1: 100, 2: 50}, n_chunks=3
    )
    on_disk = store.read_manifest(filled)
    assert on_disk == manifest
    assert on_disk["study_hash"] == study.content_hash() and on_disk["n_samples"] == 250
    assert on_disk["chunk_size"] == 100 and on_disk["chunks_done"] == {"0": 100, "1": 100, "2": 50}
    assert on_disk["complete"] and on_disk["jaxvib_version"] == __version__
    assert on_disk["created"] <= on_disk["updated"]
    again = parse_study_text(store.read_study_text(filled), source="manifest")
    assert again.content_hash() == study.content_hash()
    assert again.output_dir == str(filled)  # the study file describes the run that made it
    # the manifest is a zero-row file of the row schema, so any reader of DIR ignores it
    assert pq.read_table(filled / store.MANIFEST_NAME).num_rows == 0
    assert pq.read_schema(filled / store.MANIFEST_NAME).names == store.result_columns(
        part_spec(study)
    )


def test_check_part_accepts_a_good_part(study, filled):
    cols = store.result_columns(part_spec(study))
    assert (
        store.check_part(filled / "part-000001.parquet", part_spec(study), 1, 100, 200, cols)
        is None
    )
    assert store.part_is_whole(filled / "part-000001.parquet", part_spec(study), 1, 100, 200)


def test_check_part_names_what_is_wrong(study, filled):
    cols = store.result_columns(part_spec(study))
    path = filled / "part-000001.parquet"
    assert "chunk" in store.check_part(path, part_spec(study), 2, 100, 200, cols)
    assert "metadata start" in store.check_part(path, part_spec(study), 1, 101, 200, cols)
    # right metadata, wrong rows: a part claiming chunk 2 but holding 100..199
    table = fake_table(study, 100, 200)
    store.write_part(filled, 2, table, store.part_metadata(part_spec(study), 2, 200, 250))
    problem = store.check_part(filled / "part-000002.parquet", part_spec(study), 2, 200, 250, cols)
    assert problem == "100 rows, expected 50"
    store.write_part(
        filled, 2, table.slice(0, 50), store.part_metadata(part_spec(study), 2, 200, 250)
    )
    problem = store.check_part(filled / "part-000002.parquet", part_spec(study), 2, 200, 250, cols)
    assert problem == "sample_id is not 200..249"
    path.write_bytes(path.read_bytes()[:-40])  # truncated footer
    assert store.check_part(path, part_spec(study), 1, 100, 200, cols).startswith("unreadable")
    assert not store.part_is_whole(path, part_spec(study), 1, 100, 200)


def test_part_of_another_study_is_a_problem(study, filled):
    other = study.replace(seed=study.seed + 1)
    cols = store.result_columns(part_spec(other))
    problem = store.check_part(filled / "part-000000.parquet", part_spec(other), 0, 0, 100, cols)
    assert problem == f"study_hash {study.content_hash()[:12]} is not this study's"


def test_open_run_refuses_another_study_and_foreign_files(study, filled, tmp_path):
    with pytest.raises(store.StoreError, match="different study"):
        store.open_run(run_spec(study.replace(seed=study.seed + 1), filled), filled)
    with pytest.raises(store.StoreError, match="holds this study") as err:
        store.open_run(run_spec(study.replace(chunk_size=50), filled), filled)  # other chunks
    text = str(err.value)
    assert str(filled) in text and "chunk_size 100" in text and "chunk_size 50" in text
    assert text.count(study.content_hash()[:12]) == 1
    foreign = tmp_path / "home"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(store.StoreError, match="not a jaxvib results directory"):
        store.open_run(run_spec(study, foreign), foreign)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]  # nothing written
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(store.StoreError, match="not a directory"):
        store.open_run(run_spec(study, afile), afile)


def test_set_aside_keeps_every_copy(filled):
    first = store.set_aside(filled / "part-000000.parquet")
    (filled / "part-000000.parquet").write_bytes(b"second bad copy")
    second = store.set_aside(filled / "part-000000.parquet")
    assert first == filled / "_jaxvib/bad/part-000000.parquet.bad" and first.exists()
    assert second.name == "part-000000.parquet.bad1" and second.read_bytes() == b"second bad copy"
    assert 0 not in store.part_files(filled)


def test_remove_temporaries_only_touches_dead_writers(filled):
    import os
    import subprocess
    import sys

    from jaxvib.store.atomic import host_tag

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    dead = filled / f".part-000001.parquet.{host_tag()}.{proc.pid}.0123abcd.tmp"
    live = filled / f".part-000002.parquet.{host_tag()}.{os.getppid()}.0123abcd.tmp"
    other = filled / f".part-000002.parquet.otherhost.{proc.pid}.0123abcd.tmp"
    for path in (dead, live, other):
        path.write_bytes(b"x")
    assert store.remove_temporaries(filled) == [dead.name]
    assert live.exists() and other.exists()
    assert sorted(store.part_files(filled)) == [0, 1, 2]


def test_read_results_of_empty_directory(tmp_path):
    with pytest.raises(store.StoreError, match="no result parts"):
        store.read_results(tmp_path)
