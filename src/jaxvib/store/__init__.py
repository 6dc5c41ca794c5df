"""A study's results on disk: a directory of verified Parquet parts with one writer at a time.

Modules: :mod:`~jaxvib.store.spec` (what the store is told of a run: :class:`PartSpec`,
:class:`RunSpec`, and the :class:`ChunkRecord` of each chunk written),
:mod:`~jaxvib.store.layout` (names), :mod:`~jaxvib.store.schema` (the row schema),
:mod:`~jaxvib.store.atomic` (atomic writes), :mod:`~jaxvib.store.parts` (part metadata and
checks), :mod:`~jaxvib.store.manifest`, :mod:`~jaxvib.store.lock` (the writer lock),
:mod:`~jaxvib.store.resume` (open a directory for a run: check, lock, scan, repair),
:mod:`~jaxvib.store.reader` (verified reads). The statuses it stores are
:mod:`jaxvib.status`'s, which the evaluator produces.
"""

from jaxvib.store.atomic import write_table, write_text
from jaxvib.store.layout import (
    MANIFEST_NAME,
    PART_RE,
    RUN_DIR,
    StoreError,
    part_files,
    part_name,
    plan_chunks,
)
from jaxvib.store.lock import LockedError, RunLock
from jaxvib.store.manifest import read_manifest, read_study_text, write_manifest
from jaxvib.store.parts import (
    check_part,
    code_fingerprint,
    content_digest,
    count_failed,
    kept_chunk,
    part_digest,
    part_is_whole,
    part_metadata,
    read_part_metadata,
    remove_temporaries,
    set_aside,
    write_chunk,
    write_part,
)
from jaxvib.store.reader import (
    DamagedError,
    ResultsWarning,
    Verification,
    read_results,
    scan_results,
    verify_results,
)
from jaxvib.store.resume import Prepared, finalize, open_run
from jaxvib.store.schema import result_columns, result_schema, rows_table
from jaxvib.store.spec import ChunkRecord, PartSpec, RunSpec

__all__ = [
    "MANIFEST_NAME", "PART_RE", "RUN_DIR", "ChunkRecord", "DamagedError", "LockedError",
    "PartSpec", "Prepared", "ResultsWarning", "RunLock", "RunSpec", "StoreError", "Verification",
    "check_part", "code_fingerprint", "content_digest", "count_failed", "finalize", "kept_chunk",
    "open_run", "part_digest", "part_files", "part_is_whole", "part_metadata", "part_name",
    "plan_chunks", "read_manifest", "read_part_metadata", "read_results", "read_study_text",
    "remove_temporaries", "result_columns", "result_schema", "rows_table", "scan_results",
    "set_aside", "verify_results", "write_chunk", "write_manifest", "write_part", "write_table",
    "write_text",
]  # fmt: skip
