"""``jaxvib verify`` (issue 28 G3): rows recomputed and compared bit for bit; a part that
matches is verified again, one that differs is named and set aside, and a run recomputes it.
On every registered model, a small mc study."""

from __future__ import annotations

import json
import re
import warnings

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from jaxvib import store
from jaxvib.cli import app
from jaxvib.driver import run_study
from jaxvib.driver.verify import verify_run
from jaxvib.models import MODELS
from jaxvib.report.summary import summarize_directory
from jaxvib.study import default_study

CHUNK = 16


def _study(model: str):
    return default_study(model).replace(
        n_samples=3 * CHUNK, chunk_size=CHUNK, design="mc", n_frequencies=3, seed=11
    )


def _rewrite(path, change):
    """Rewrite a part with ``change(mlrf_hz as numpy) -> numpy``, its metadata and valid page
    checksums: what pyarrow lets anyone do."""
    table = pq.read_table(path)
    column = table.column("mlrf_hz").to_numpy(zero_copy_only=False).copy()
    new = pa.array(change(column), type=pa.float64(), from_pandas=True)
    forged = table.set_column(table.schema.get_field_index("mlrf_hz"), "mlrf_hz", new)
    pq.write_table(forged.replace_schema_metadata(table.schema.metadata), path,
                   write_page_checksum=True)  # fmt: skip


def _one_ulp_up(values):
    out = values.copy()
    out[3] = np.nextafter(out[3], np.inf)  # row 3 of the part: one bit of one number
    return out


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", store.ResultsWarning)
        return fn(*args, **kwargs)


@pytest.mark.parametrize("model", list(MODELS))
def test_verify_names_and_sets_aside_a_forged_part_of_a_rebuilt_manifest(model, tmp_path):
    study, out = _study(model), tmp_path / "run"
    run_study(study, out, executor="inprocess")
    reference = store.read_results(out)
    first = verify_run(out, fraction=0.1)
    assert first.ok and [p.verdict for p in first.parts] == ["match"] * 3
    assert all(p.checked == 4 for p in first.parts)  # at least MIN_ROWS of 16

    _rewrite(out / "part-000001.parquet", lambda v: v * 1000.0)  # the repro
    (out / store.MANIFEST_NAME).unlink()
    run_study(study, out, executor="inprocess")  # rebuilds the manifest: all unverified
    assert _quiet(summarize_directory, out).unverified == (0, 1, 2)

    found = verify_run(out, fraction=0.1)
    assert [p.verdict for p in found.parts] == ["match", "mismatch", "match"]
    assert re.search(
        r"^column mlrf_hz at sample_id (1[6-9]|2\d|3[01]): stored ", found.parts[1].detail
    )
    assert found.unverified == () and not found.ok
    assert (out / "_jaxvib/bad/part-000001.parquet.bad").exists()
    after = _quiet(summarize_directory, out)
    assert after.unverified == () and after.missing_chunks == (1,)

    info = run_study(study, out, executor="inprocess")  # recomputes the part set aside
    assert info.computed == 1 and info.complete
    pd.testing.assert_frame_equal(store.read_results(out), reference, check_exact=True)


def test_verify_all_finds_one_bit_of_one_row_and_the_cli_says_so(tmp_path):
    study, out = _study("howitzer"), tmp_path / "run"
    run_study(study, out, executor="inprocess")
    reference = store.read_results(out)
    _rewrite(out / "part-000002.parquet", _one_ulp_up)
    (out / store.MANIFEST_NAME).write_bytes(b"not parquet")
    run_study(study, out, executor="inprocess")
    result = CliRunner().invoke(app, ["verify", str(out), "--all", "--json"])
    assert result.exit_code == 1, result.output
    report = json.loads(result.stdout)
    assert [p["verdict"] for p in report["parts"]] == ["match", "match", "mismatch"]
    assert all(p["checked"] == CHUNK for p in report["parts"])
    assert "mlrf_hz at sample_id 35" in report["parts"][2]["detail"]
    assert "part-000002.parquet: its rows differ" in result.stderr
    run_study(study, out, executor="inprocess")
    pd.testing.assert_frame_equal(store.read_results(out), reference, check_exact=True)
    clean = CliRunner().invoke(app, ["verify", str(out), "--fraction", "0.5"])
    assert clean.exit_code == 0 and "3 part(s) match, 0 set aside" in clean.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["--fraction", "0"], "--fraction must be in (0, 1]; got 0.0"),
        (["--fraction", "1.5"], "--fraction must be in (0, 1]; got 1.5"),
        (["--fraction", "nan"], "--fraction must be in (0, 1]; got nan"),
        (["--all", "--fraction", "0.5"], "give --fraction F or --all, not both"),
    ],
)
def test_verify_options_are_refused_in_one_line_before_anything(args, message, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    result = CliRunner().invoke(app, ["verify", str(out), *args])
    assert result.exit_code == 2 and result.stderr.strip() == f"error: {message}"
    assert list(out.iterdir()) == []


def test_verify_without_a_manifest_says_what_to_do(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    result = CliRunner().invoke(app, ["verify", str(out)])
    assert result.exit_code == 2 and "no readable manifest" in result.stderr
    assert "run the study on this directory first" in result.stderr
    assert list(out.iterdir()) == []
