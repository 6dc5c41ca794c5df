"""A lost or damaged manifest never re-blesses parts (issue 28 G3), without JAX (made-up rows):
the parts a rebuilt manifest adopts stay unverified in the store, the reader, the summary and
its JSON and text, through later runs, until their rows are checked (``jaxvib verify``:
tests/test_verify.py)."""

from __future__ import annotations

import json
import warnings

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import test_store_integrity
import typer
from typer.testing import CliRunner

from jaxvib import store
from jaxvib.driver.spec import run_spec
from jaxvib.report.summary import format_summary, summarize_directory

# test_store_integrity's fixtures: its small mc study, and a run of its made-up rows written
# afresh for each test
study, run = test_store_integrity.study, test_store_integrity.run


def _forge(path):
    """Rewrite a part with mlrf_hz x 1000, its metadata and valid page checksums (the
    issue's repro)."""
    table = pq.read_table(path)
    scaled = pa.compute.multiply(table.column("mlrf_hz"), 1000.0)
    forged = table.set_column(table.schema.get_field_index("mlrf_hz"), "mlrf_hz", scaled)
    pq.write_table(forged.replace_schema_metadata(table.schema.metadata), path,
                   write_page_checksum=True)  # fmt: skip


def _reopen(study, run):
    """What `jaxvib run` does to the directory before and after its (here empty) work."""
    prepared = store.open_run(run_spec(study, run), run)
    try:
        store.finalize(prepared)
    finally:
        prepared.close()
    return prepared


@pytest.mark.parametrize("loss", ["deleted", "garbled"])
def test_a_rebuilt_manifest_keeps_every_part_unverified(study, run, loss):
    """The repro: a part rewritten (mlrf_hz x 1000, valid checksums), the manifest deleted
    or garbled, a run: the summary reported 715.69 Hz with no warning."""
    honest = summarize_directory(run).statistics.mlrf_mean_hz
    _forge(run / "part-000001.parquet")
    manifest = run / store.MANIFEST_NAME
    if loss == "deleted":
        manifest.unlink()
    else:
        manifest.write_bytes(b"garbage, not parquet")
    prepared = _reopen(study, run)
    assert prepared.unverified == {0, 1, 2} and prepared.missing == []
    assert any("3 part(s) UNVERIFIED" in line for line in prepared.notes)
    assert store.read_manifest(run)["unverified"] == [0, 1, 2]
    _reopen(study, run)  # a second run does not bless them either
    assert store.read_manifest(run)["unverified"] == [0, 1, 2]

    summary = summarize_directory(run)
    assert summary.statistics.mlrf_mean_hz > 100 * honest  # the forged rows are read ...
    assert summary.unverified == (0, 1, 2)  # ... and said to be unverified
    assert any("UNVERIFIED" in line and "jaxvib verify" in line for line in summary.warnings)
    assert summary.to_dict()["unverified"] == [0, 1, 2]
    assert "UNVERIFIED: 3 part(s), chunks [0, 1, 2]" in format_summary(summary)
    with pytest.warns(store.ResultsWarning, match="UNVERIFIED"):
        store.read_results(run)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", store.ResultsWarning)
        assert store.verify_results(run).unverified == (0, 1, 2)


def test_an_unverified_part_changed_again_is_damaged(study, run):
    """Unverified is not unchecked: the digest taken when the part was adopted still holds
    it, so a later change is damage, set aside by the next run."""
    (run / store.MANIFEST_NAME).unlink()
    _reopen(study, run)
    _forge(run / "part-000002.parquet")
    with pytest.raises(store.DamagedError, match="part-000002.parquet: content"):
        store.read_results(run)
    prepared = _reopen(study, run)
    assert [c for c, _, _ in prepared.missing] == [2] and prepared.unverified == {0, 1}


def test_without_a_manifest_every_part_read_is_unverified(study, run):
    (run / store.MANIFEST_NAME).unlink()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", store.ResultsWarning)
        res = store.verify_results(run)
    assert res.unverified == (0, 1, 2) and not res.complete


def test_a_run_written_by_jaxvib_has_nothing_unverified(study, run):
    summary = summarize_directory(run)
    assert summary.unverified == () and store.read_manifest(run)["unverified"] == []
    assert not any("UNVERIFIED" in line for line in summary.warnings)


def test_the_summary_command_prints_and_carries_unverified(study, run):
    from jaxvib.cli.run import register

    app = typer.Typer()
    register(app)
    (run / store.MANIFEST_NAME).unlink()
    _reopen(study, run)
    text = CliRunner().invoke(app, ["summary", str(run)])
    assert text.exit_code == 0 and "UNVERIFIED: 3 part(s)" in text.stdout
    out = CliRunner().invoke(app, ["summary", str(run), "--json"])
    assert json.loads(out.stdout)["unverified"] == [0, 1, 2]
