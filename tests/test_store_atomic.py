"""The atomic writers: unique exclusive temporaries, no following of planted symlinks."""

from __future__ import annotations

import os

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from jaxvib.store import atomic


def test_write_table_round_trips_with_metadata(tmp_path):
    table = pa.table({"a": [1, 2, 3]})
    path = atomic.write_table(tmp_path / "t.parquet", table, {"k": "v"})
    assert pq.read_table(path).column("a").to_pylist() == [1, 2, 3]
    assert pq.read_schema(path).metadata[b"k"] == b"v"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.parquet"]  # no temporary left


def test_temporaries_are_unique_and_carry_the_pid(tmp_path):
    names = {atomic.temporary_path(tmp_path / "x").name for _ in range(100)}
    assert len(names) == 100
    assert all(atomic.temporary_owner(n) == (atomic.host_tag(), os.getpid()) for n in names)
    assert atomic.temporary_owner("._manifest.json.tmp") is None


def test_a_planted_symlink_is_not_followed(tmp_path, monkeypatch):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    planted = tmp_path / ".target.json.h.123.deadbeef.tmp"
    planted.symlink_to(victim)
    names = iter([planted, tmp_path / ".target.json.h.123.cafef00d.tmp"])
    monkeypatch.setattr(atomic, "temporary_path", lambda path: next(names))
    atomic.write_text(tmp_path / "target.json", "{}")
    assert victim.read_text() == "precious"  # the symlink's target is untouched
    assert (tmp_path / "target.json").read_text() == "{}"
    assert planted.is_symlink()


def test_exclusive_open_refuses_an_existing_symlink(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    link = tmp_path / "link"
    link.symlink_to(victim)
    with pytest.raises(FileExistsError):
        os.open(link, atomic._FLAGS, 0o644)
    assert victim.read_text() == "precious"


def test_a_failed_write_leaves_no_temporary(tmp_path, monkeypatch):
    def broken(table, handle, **kwargs):
        handle.write(b"PAR1 half")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", broken)
    with pytest.raises(OSError, match="disk full"):
        atomic.write_table(tmp_path / "t.parquet", pa.table({"a": [1]}))
    assert list(tmp_path.iterdir()) == []


def test_only_dead_local_writers_are_dead(tmp_path):
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    host = atomic.host_tag()
    assert atomic.owner_is_dead(f".p.parquet.{host}.{proc.pid}.0123abcd.tmp")
    assert not atomic.owner_is_dead(f".p.parquet.{host}.1.0123abcd.tmp")  # init is alive
    assert not atomic.owner_is_dead(f".p.parquet.otherhost.{proc.pid}.0123abcd.tmp")
    assert not atomic.owner_is_dead("._manifest.json.tmp")
