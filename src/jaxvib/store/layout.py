"""Names in a results directory ``DIR``.

``DIR`` holds the Parquet parts and one ``_jaxvib/`` folder for the run's own state::

    part-000000.parquet ...        one per chunk, rows sample_id start..stop-1
    .part-000003.parquet.H.P.R.tmp a part being written by PID P on host H (renamed when whole)
    _jaxvib/manifest.parquet       zero rows of the row schema; its key-value metadata holds
                                   the manifest (JSON: study hash, chunks done and the
                                   sha256 of each one's part as written, the chunks kept
                                   unverified after a lost manifest, writer) and the
                                   study TOML that made the run (output_dir: this DIR)
    _jaxvib/.manifest.parquet.H.P.R.tmp  the manifest being written (removed once dead)
    _jaxvib/lock                   the writer lock (flock; always empty)
    _jaxvib/bad/                   parts found damaged, set aside (never deleted)

Everything else a command writes about a run goes BESIDE it, never inside (the one output
rule, :func:`analysis_dir` and :func:`report_path`), so that ``DIR`` stays one dataset::

    DIR_analyses/<command>/        one folder per analysis command (sensitivity, morris, ...),
                                   each with its tables, figures and its ``record.json``
    DIR_report.html                the HTML report of the run and its analyses

Only regular files are read, and ``_jaxvib`` and ``_jaxvib/bad`` must be real directories
(:func:`check_run_dirs`): no link inside ``DIR`` is followed.

Why a Parquet manifest: polars walks a directory recursively and refuses one holding any
non-empty file whose extension is not ``.parquet`` ("directory contained paths with
different file extensions", polars 2.2), while pyarrow.dataset (and so pandas) skip names
starting with ``_``. A zero-row file of the same schema, and an empty lock file (polars
skips empty files), keep ``pl.read_parquet(DIR)`` and ``pd.read_parquet(DIR)`` equal on a
directory no run is writing and no repair has set a part aside in (a temporary or a
``.bad`` file is such a file: polars walks ``_jaxvib`` too); ``pl.read_parquet(DIR /
"part-*.parquet")`` reads the parts alone in every case.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

RUN_DIR = "_jaxvib"
MANIFEST_NAME = f"{RUN_DIR}/manifest.parquet"
BAD_DIR = f"{RUN_DIR}/bad"
PART_RE = re.compile(r"^part-(\d{6})\.parquet$")
ANALYSES_SUFFIX = "_analyses"
REPORT_SUFFIX = "_report.html"
RECORD_NAME = "record.json"


class StoreError(ValueError):
    """A results directory that cannot be used or read; the message says which and why."""


def check_run_dirs(out_dir: Path) -> None:
    """Refuse ``DIR/_jaxvib`` or ``DIR/_jaxvib/bad`` if either is a symbolic link or not a
    directory: the lock, the manifest and set-aside parts would go where the link points."""
    for name in (RUN_DIR, BAD_DIR):
        path = Path(out_dir) / name
        if path.is_symlink():
            raise StoreError(
                f"{path}: is a symbolic link (to {os.readlink(path)}); jaxvib follows no link "
                "inside a results directory: remove it"
            )
        if path.exists() and not path.is_dir():
            raise StoreError(f"{path}: exists and is not a directory; remove it")


def part_name(chunk: int) -> str:
    """File name of chunk ``chunk``'s part: ``part-000042.parquet``."""
    return f"part-{chunk:06d}.parquet"


def part_files(out_dir: Path) -> dict[int, Path]:
    """chunk id -> path of every ``part-NNNNNN.parquet`` in ``out_dir`` (sorted)."""
    found = {}
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        return {}
    for path in out_dir.iterdir():
        match = PART_RE.match(path.name)
        if match:
            found[int(match.group(1))] = path
    return dict(sorted(found.items()))


def plan_chunks(n_samples: int, chunk_size: int) -> list[tuple[int, int, int]]:
    """(chunk id, start, stop) for every chunk; the last may be shorter."""
    n, size = int(n_samples), int(chunk_size)
    return [(c, lo, min(lo + size, n)) for c, lo in enumerate(range(0, n, size))]


def analyses_dir(run_dir: Path) -> Path:
    """``DIR_analyses``: the folder beside run directory ``DIR`` that holds its analyses."""
    run_dir = Path(run_dir)
    return run_dir.with_name(run_dir.name + ANALYSES_SUFFIX)


def analysis_dir(run_dir: Path, command: str) -> Path:
    """``DIR_analyses/<command>``: the default output folder of analysis ``command`` of the
    study whose run directory (``output_dir``) is ``DIR``; never inside ``DIR``."""
    return analyses_dir(run_dir) / command


def report_path(run_dir: Path) -> Path:
    """``DIR_report.html``: the default HTML report of run directory ``DIR``."""
    run_dir = Path(run_dir)
    return run_dir.with_name(run_dir.name + REPORT_SUFFIX)
