"""A results directory tampered with, as a hostile user would (issue 21): parts rewritten with
valid checksums, footers that are not UTF-8, foreign files and links named like parts, FIFOs,
links inside ``_jaxvib``, leftover manifest temporaries. No JAX: made-up rows."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import test_store_integrity
from test_store_integrity import make_run

from jaxvib import store
from jaxvib.driver.spec import part_spec, run_spec
from jaxvib.store.atomic import host_tag

# test_store_integrity's fixtures: its small mc study, and a run of its made-up rows written
# afresh for each test
study, run = test_store_integrity.study, test_store_integrity.run


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _quiet_verify(run, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", store.ResultsWarning)
        return store.verify_results(run, **kwargs)


def test_a_part_rewritten_with_valid_checksums_is_damaged(study, run):
    """Item 7: pyarrow can rewrite a part with its metadata and fresh page checksums; only the
    digest recorded when jaxvib wrote it tells the copy from the original."""
    path = run / "part-000001.parquet"
    table = pq.read_table(path)
    scaled = pa.compute.multiply(table.column("mlrf_hz"), 1000.0)
    forged = table.set_column(table.schema.get_field_index("mlrf_hz"), "mlrf_hz", scaled)
    pq.write_table(forged.replace_schema_metadata(table.schema.metadata), path,
                   write_page_checksum=True)  # fmt: skip
    with pytest.raises(store.DamagedError, match=r"part-000001.parquet: content .* not what"):
        store.read_results(run)
    prepared = store.open_run(run_spec(study, run), run)
    prepared.close()
    assert [c for c, _, _ in prepared.missing] == [1]
    assert "part-000001.parquet: content" in prepared.problems[0]
    assert (run / "_jaxvib/bad/part-000001.parquet.bad").exists()


def test_the_manifest_records_each_parts_digest(study, run):
    manifest = store.read_manifest(run)
    assert manifest["digests"] == {
        str(c): store.part_digest(p) for c, p in store.part_files(run).items()
    }


def test_a_part_the_manifest_does_not_record_is_not_read(study, run):
    """A part that no commit recorded (its writer died before the manifest, or it was copied
    in) is not read; a run sets it aside and recomputes it (issue 28 G3: nothing vouches for
    it, so a run must not bless it)."""
    manifest = store.read_manifest(run)
    digests = {int(c): d for c, d in manifest["digests"].items() if c != "2"}
    store.write_manifest(run, run_spec(study, run), {0: 100, 1: 100}, n_chunks=3, digests=digests)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = store.verify_results(run)  # a run may be writing it: missing, not damaged
        frame = store.read_results(run)
    assert any("part-000002.parquet: not recorded in the" in str(w.message) for w in caught)
    assert res.missing == (2,) and not res.complete and len(frame) == 200
    prepared = store.open_run(run_spec(study, run), run)
    prepared.close()
    assert [c for c, _, _ in prepared.missing] == [2]
    assert "part-000002.parquet: not recorded in the manifest" in prepared.problems[0]
    assert (run / "_jaxvib/bad/part-000002.parquet.bad").exists()


def _with_bad_byte(path, key: bytes):
    """Rewrite the Parquet file at ``path`` with an invalid UTF-8 byte in metadata ``key``."""
    table = pq.read_table(path)
    meta = dict(table.schema.metadata)
    meta[key] = b"\xa1" + meta[key][1:]
    pq.write_table(table.replace_schema_metadata(meta), path, write_page_checksum=True)


def test_a_footer_byte_that_is_not_utf8_names_the_part(study, run):
    """Item 5: a metadata value with an invalid UTF-8 byte made every reader and the resume
    fail with a bare UnicodeDecodeError."""
    path = run / "part-000001.parquet"
    _with_bad_byte(path, b"study_hash")
    with pytest.raises(store.DamagedError, match="part-000001.parquet"):
        store.read_results(run)
    cols = store.result_columns(part_spec(study))
    _, problem = store.parts.verify_part(
        path, hashes={study.content_hash()}, chunk=1, start=100, stop=200, columns=cols
    )
    assert problem.startswith("metadata is not valid UTF-8")
    assert store.parts.part_footer(path) is None
    prepared = store.open_run(run_spec(study, run), run)
    prepared.close()
    assert [c for c, _, _ in prepared.missing] == [1]


def test_a_manifest_byte_that_is_not_utf8_is_a_damaged_manifest(study, run):
    _with_bad_byte(run / store.MANIFEST_NAME, b"jaxvib.manifest")
    with pytest.raises(store.StoreError, match="damaged manifest"):
        store.read_manifest(run)
    prepared = store.open_run(run_spec(study, run), run)
    prepared.close()
    assert prepared.missing == [] and "rebuilding it from the parts" in prepared.notes[0]


def test_foreign_files_named_like_parts_are_set_aside_by_a_run(study, run, tmp_path):
    """Item 6: another study's part, a symlink to a part, a Parquet file without jaxvib's
    metadata: `summary` named them and said to run again, and `run` refused."""
    other = make_run(study.replace(seed=study.seed + 1), tmp_path / "other")
    (run / "part-000000.parquet").write_bytes((other / "part-000000.parquet").read_bytes())
    target = tmp_path / "elsewhere.parquet"
    target.write_bytes((run / "part-000001.parquet").read_bytes())
    (run / "part-000001.parquet").unlink()
    (run / "part-000001.parquet").symlink_to(target)
    pq.write_table(pq.read_table(run / "part-000002.parquet").replace_schema_metadata(None),
                   run / "part-000002.parquet")  # fmt: skip
    with pytest.raises(store.StoreError, match="no part passed verification") as err:
        _quiet_verify(run, on_damage="exclude")
    assert all(f"part-00000{c}.parquet" in str(err.value) for c in range(3))
    prepared = store.open_run(run_spec(study, run), run)
    prepared.close()
    assert [c for c, _, _ in prepared.missing] == [0, 1, 2] and len(prepared.problems) == 3
    assert "symbolic link" in " ".join(prepared.problems)
    assert target.exists() and sorted(store.part_files(run)) == []
    assert (run / "_jaxvib/bad/part-000001.parquet.bad").is_symlink()  # the link, not its target


@pytest.mark.timeout(60)
def test_a_fifo_named_like_a_part_is_never_opened_for_reading(study, run):
    """Item 8: opening a FIFO waits for a writer; the reader and the resume hung there."""
    path = run / "part-000001.parquet"
    path.unlink()
    os.mkfifo(path)
    res = _quiet_verify(run, on_damage="exclude")
    assert any("part-000001.parquet: is not a regular file" in d for d in res.damaged)
    assert store.parts.part_footer(path) is None
    assert not store.part_is_whole(path, part_spec(study), 1, 100, 200)
    prepared = store.open_run(run_spec(study, run), run)
    prepared.close()
    assert [c for c, _, _ in prepared.missing] == [1]


def test_dead_manifest_temporaries_are_removed(study, run):
    """Item 4: only part temporaries were cleaned; a kill during a manifest write left its
    temporary in _jaxvib/ for ever (and it breaks polars.read_parquet(DIR))."""
    dead = run / store.RUN_DIR / f".manifest.parquet.{host_tag()}.{_dead_pid()}.0123abcd.tmp"
    live = run / store.RUN_DIR / f".manifest.parquet.{host_tag()}.{os.getppid()}.0123abcd.tmp"
    dead.write_bytes(b"half a manifest")
    live.write_bytes(b"a live writer's manifest")
    prepared = store.open_run(run_spec(study, run), run)
    prepared.close()
    assert not dead.exists() and live.exists() and dead.name in prepared.removed
    live.unlink()
    try:
        import polars as pl
    except ImportError:
        return
    assert pl.read_parquet(run).height == study.n_samples
    (run / f".part-000001.parquet.{host_tag()}.{os.getpid()}.0123abcd.tmp").write_bytes(b"x")
    (run / "_jaxvib" / "bad").mkdir()
    (run / "_jaxvib" / "bad" / "part-000002.parquet.bad").write_bytes(b"set aside")
    assert pl.read_parquet(run / "part-*.parquet").height == study.n_samples  # the README's way


def test_links_inside_the_run_directory_are_refused(study, run, tmp_path):
    """Item 11: a symlinked _jaxvib (or _jaxvib/bad) took the lock, the manifest and
    set-aside parts to wherever it pointed."""
    outside = tmp_path / "outside"
    outside.mkdir()
    bad = run / "_jaxvib" / "bad"
    bad.symlink_to(outside)
    (run / "part-000001.parquet").write_bytes(b"damaged")
    with pytest.raises(store.StoreError, match=r"_jaxvib/bad: is a symbolic link"):
        store.open_run(run_spec(study, run), run)
    assert list(outside.iterdir()) == [] and (run / "part-000001.parquet").exists()
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    (fresh / "_jaxvib").symlink_to(outside)
    with pytest.raises(store.StoreError, match=r"_jaxvib: is a symbolic link"):
        store.open_run(run_spec(study, fresh), fresh)
    with pytest.raises(store.StoreError, match=r"_jaxvib: is a symbolic link"):
        store.RunLock(fresh).acquire()
    assert list(outside.iterdir()) == []


def test_a_linked_chunk_lock_is_refused(tmp_path):
    from jaxvib.driver.dask import _chunk_lock

    outside = tmp_path / "target"
    outside.write_bytes(b"")
    (tmp_path / "_jaxvib").mkdir()
    (tmp_path / "_jaxvib" / "chunks.lock").symlink_to(outside)
    with pytest.raises(store.StoreError, match="chunks.lock"), _chunk_lock(tmp_path, 3):
        pass


def test_a_run_refused_as_the_holder_starts_names_it(study, tmp_path):
    """Minor: two runs started at the same instant; the refused one named "a process that
    has not recorded itself yet" because the holder had not written the manifest yet."""
    import threading

    out = tmp_path / "fresh"
    lock = store.RunLock(out).acquire()  # the holder, before its first manifest
    try:
        record = threading.Timer(
            0.3, store.write_manifest, (out, run_spec(study, out), {}), {"n_chunks": 3}
        )
        record.start()
        with pytest.raises(store.LockedError, match=rf"PID {os.getpid()} on host"):
            store.open_run(run_spec(study, out), out)
        record.join()
    finally:
        lock.release()


def test_a_complete_read_only_directory_can_be_run_again(study, run, monkeypatch):
    """Minor: a complete directory on read-only storage failed creating the lock although
    nothing was left to compute."""
    import errno

    from jaxvib.driver import run_study

    def read_only(self):
        raise OSError(errno.EROFS, "Read-only file system", str(self.path))

    listing = {p: p.stat().st_mtime_ns for p in run.rglob("*")}
    monkeypatch.setattr(store.RunLock, "acquire", read_only)
    info = run_study(study, run, executor="inprocess")
    assert info.complete and info.computed == 0 and "cannot be written" in info.notes[0]
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*")} == listing  # nothing written
    (run / "part-000002.parquet").unlink()
    with pytest.raises(store.StoreError, match=r"Read-only file system\) and part-000002.parquet"):
        store.open_run(run_spec(study, run), run)
