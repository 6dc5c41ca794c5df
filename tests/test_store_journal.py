"""The manifest's journal (issue 29 item 3: no per-chunk cost that grows with the chunks done),
without JAX (made-up rows): a chunk that lands appends one line; the manifest read back
carries it; a torn, changed or stale line vouches for nothing, and the part it named is set
aside and recomputed by the next run, as a part written just before a crash always was."""

from __future__ import annotations

import json
import os

import pytest
from test_store_integrity import fake_table

from jaxvib import store
from jaxvib.driver.spec import part_spec, run_spec
from jaxvib.store import journal
from jaxvib.store.manifest import read_manifest
from jaxvib.study import default_study


@pytest.fixture(scope="module")
def study():
    return default_study().replace(n_samples=350, chunk_size=100, n_frequencies=3, design="mc")


def _land(study, out, prepared, chunk):
    _, lo, hi = prepared.plan[chunk]
    meta = store.part_metadata(part_spec(study), chunk, lo, hi)
    digest = store.write_part(out, chunk, fake_table(study, lo, hi), meta)
    prepared.land(chunk, hi - lo, digest)


def _interrupted(study, out, chunks):
    """A run that landed ``chunks`` and ended without its final manifest (killed)."""
    prepared = store.open_run(run_spec(study, out), out)
    for chunk in chunks:
        _land(study, out, prepared, chunk)
    prepared.close()  # the lock goes with the process; finalize never ran
    return prepared


def _resumed(study, out):
    prepared = store.open_run(run_spec(study, out), out)
    try:
        return prepared, sorted(c for c, _, _ in prepared.missing)
    finally:
        prepared.close()


def test_landed_chunks_are_read_back_with_the_manifest(study, tmp_path):
    out = tmp_path / "run"
    prepared = _interrupted(study, out, [0, 2])
    manifest = read_manifest(out)
    assert manifest["chunks_done"] == {"0": 100, "2": 100}
    assert set(manifest["digests"]) == {"0", "2"} and not manifest["complete"]
    assert manifest["digests"]["2"] == prepared.digests[2]
    lines = (out / journal.JOURNAL_NAME).read_text().splitlines()
    assert [json.loads(line)["journal"] for line in lines] == [prepared.journal] * 2
    # the next run keeps both parts (verified: their digests were recorded as written),
    # folds the journal into its manifest and removes it
    again, missing = _resumed(study, out)
    assert missing == [1, 3] and not again.unverified and again.problems == []
    assert not (out / journal.JOURNAL_NAME).exists()
    assert read_manifest(out)["chunks_done"] == {"0": 100, "2": 100}


def test_a_finished_run_leaves_no_journal(study, tmp_path):
    out = tmp_path / "run"
    prepared = store.open_run(run_spec(study, out), out)
    for chunk, _, _ in prepared.plan:
        _land(study, out, prepared, chunk)
    manifest = store.finalize(prepared)
    prepared.close()
    assert manifest["complete"] and not (out / journal.JOURNAL_NAME).exists()
    assert read_manifest(out)["complete"]


@pytest.mark.parametrize("fault", ["torn", "changed", "stale"])
def test_an_unsound_line_vouches_for_nothing(study, tmp_path, fault):
    """A torn last line (a crash in the write), a changed one (its checksum fails) or one
    extending an older manifest (a journal not cleared): its part is not counted done, and
    the next run sets it aside and recomputes it; a changed line is named."""
    out = tmp_path / "run"
    _interrupted(study, out, [0, 1])
    path = out / journal.JOURNAL_NAME
    first, second = path.read_text().splitlines()
    entry = json.loads(second)
    if fault == "torn":
        path.write_text(first + "\n" + second[: len(second) // 2])
    elif fault == "changed":
        path.write_text(first + "\n" + second.replace('"rows":100', '"rows":101') + "\n")
    else:
        entry["journal"] = "0" * 16  # another manifest's token, its checksum made anew
        entry["check"] = journal._checksum(entry)
        path.write_text(first + "\n" + json.dumps(entry) + "\n")
    manifest = read_manifest(out)
    assert manifest["chunks_done"] == {"0": 100}
    named = manifest.get("journal_problems", [])
    assert (named == [f"{path}: line 2 is damaged; the chunk it records is not"]) == (
        fault == "changed"
    )
    again, missing = _resumed(study, out)
    assert missing == [1, 2, 3]
    assert [p.split(":")[0] for p in again.problems] == ["part-000001.parquet"]
    assert "nothing vouches for its rows" in again.problems[0]


def test_a_journal_that_is_no_regular_file_or_too_large_is_refused(study, tmp_path):
    """A FIFO would block the reader, an endless file would be read whole: both refused in
    one line naming the journal (the manifest then counts as damaged: its parts are kept
    only as unverified)."""
    out = tmp_path / "run"
    _interrupted(study, out, [0])
    path = out / journal.JOURNAL_NAME
    path.unlink()
    os.mkfifo(path)
    with pytest.raises(store.StoreError, match="journal.jsonl: is not a regular file"):
        read_manifest(out)
    path.unlink()
    path.write_bytes(b"x" * (journal.LINE_BYTES * 4 * 2 + 1))
    with pytest.raises(store.StoreError, match="journal.jsonl: .* more than 4 chunks"):
        read_manifest(out)
