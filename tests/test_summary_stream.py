"""The summary of a results directory streams: part by part, exact, flat in N.

Synthetic runs written by the store's own writer (tests/synthetic_run.py), no JAX."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from synthetic_run import write_fake_run

from jaxvib.estimators.summary import mlrf_summary
from jaxvib.report.summary import format_summary, summarize_directory
from jaxvib.store import read_results
from jaxvib.study import default_study


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    study = default_study().replace(n_samples=5000, chunk_size=700)
    return write_fake_run(study, tmp_path_factory.mktemp("run") / "r")


def test_streamed_summary_equals_the_whole_column_summary(run_dir):
    summary = summarize_directory(run_dir, below=1.25)
    s = summary.statistics
    frame = read_results(run_dir)
    whole = mlrf_summary(
        frame["mlrf_hz"].to_numpy(dtype=np.float64, na_value=np.nan),
        frame["status"].astype(str).to_numpy(),
        below=1.25,
        frame_share=frame["mlrf_frame_share"].to_numpy(),
        rule=s.rule,
        inputs={n: frame[n].to_numpy() for n in default_study().varied_names},
    )
    assert s == whole  # exact: the same rows, the same float operations
    ids = np.arange(5000)
    bad, mixed = ids % 7 == 0, (ids % 11 == 0) & (ids % 7 != 0)
    assert s.status_counts == {
        "mass_not_pd": int(bad.sum()),
        "mixed": int(mixed.sum()),
        "ok": int((~bad & ~mixed).sum()),
    }
    assert s.statuses_used == ("ok", "mixed") and s.excluded == {"mass_not_pd": bad.sum()}
    used = 1.0 + (ids[~bad] % 1000) / 1000.0
    assert s.n_used == used.size and s.mlrf_quantiles_hz[0.5] == np.quantile(used, 0.5)
    text = format_summary(summary)
    assert f"used = {used.size}" in text
    # rows are left out (mass_not_pd): every statistic says it is conditional, and on what
    label = f"conditional on status ok or mixed: {used.size} of 5000 rows"
    assert s.conditional.label == label and label in text
    assert s.to_dict()["below"]["conditional"] == label
    k_s = frame["K_S"].to_numpy()
    shift = k_s[~bad].mean() - k_s.mean()
    assert s.conditional.mean_shift["K_S"] == pytest.approx(shift, rel=1e-9)
    assert s.conditional.mean_shift_sd["K_S"] == pytest.approx(shift / k_s.std(), rel=1e-9)
    assert f"ok ({(~bad & ~mixed).sum()}) and mixed ({mixed.sum()})" in text


def test_the_summary_is_typed_and_its_json_object_keeps_its_order(run_dir):
    summary = summarize_directory(run_dir)
    assert summary.complete and summary.damaged_parts == () and summary.histogram is None
    assert summary.n_samples_planned == 5000 and len(summary.study_hash) == 64
    obj = summary.to_dict()  # what `jaxvib summary --json` prints
    head = ["directory", "study_hash", "n_samples_planned", "complete", "damaged_parts"]
    stats = [k for k in summary.statistics.to_dict() if k != "warnings"]  # in "warnings"
    assert list(obj) == [*head, "missing_chunks", "unverified", "warnings", *stats]
    assert summary.unverified == () and obj["unverified"] == []
    with pytest.raises(AttributeError):
        summary.statistics.n = 0
    with pytest.raises(TypeError):
        summary.statistics.status_counts["ok"] = 0


def test_ok_only_statistics_leave_mixed_rows_out(run_dir):
    s = summarize_directory(run_dir, keep_mixed=False).statistics
    ids = np.arange(5000)
    bad, mixed = ids % 7 == 0, (ids % 11 == 0) & (ids % 7 != 0)
    assert s.statuses_used == ("ok",)
    assert s.excluded == {"mass_not_pd": int(bad.sum()), "mixed": int(mixed.sum())}
    assert s.n_used == s.n_ok == int((~bad & ~mixed).sum())


def _peak_bytes(out, repeat: int = 3) -> int:
    """The least traced peak of ``repeat`` summaries: a process-wide table that grows now and
    then (the interned-string dict, resized when its slots run out; pathlib interns every
    path part) can land a one-off allocation of megabytes in one of them, which is not the
    summary's memory."""
    summarize_directory(out)  # first-use imports and caches outside the measurement
    peaks = []
    for _ in range(repeat):
        tracemalloc.start()
        try:
            summarize_directory(out)
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
    return min(peaks)


def test_summary_memory_grows_by_the_float_column_only(tmp_path):
    """Ten times the rows, in parts of the same size: the Python/numpy peak grows by at most
    three copies of the used rows' float column (the tally's parts, their concatenation,
    np.quantile's partitioned copy: 3 x 8 bytes a row) and 1 KiB of bookkeeping a part. A
    reader holding whole columns (and their status strings) grows by > 50 bytes a row."""
    sizes = (10_000, 100_000)
    peaks, used, parts = [], [], []
    for n in sizes:
        study = default_study().replace(n_samples=n, chunk_size=1000)
        out = write_fake_run(study, tmp_path / f"r{n}")
        peaks.append(_peak_bytes(out))
        used.append(summarize_directory(out).statistics.n_used)
        parts.append(n // 1000)
    bound = 3 * 8 * (used[1] - used[0]) + 1024 * (parts[1] - parts[0])
    assert peaks[1] - peaks[0] <= bound, (peaks, bound)
