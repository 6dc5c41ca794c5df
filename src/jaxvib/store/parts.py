"""Parts: one Parquet file per chunk, its metadata, checks, and setting a damaged one aside."""

from __future__ import annotations

import functools
import hashlib
import os
import stat
import time
from importlib.resources import files
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from jaxvib import _version
from jaxvib.status import usable
from jaxvib.store.atomic import TEMPORARY_RE, owner_is_dead, parquet_bytes, write_bytes
from jaxvib.store.layout import BAD_DIR, RUN_DIR, StoreError, check_run_dirs, part_name
from jaxvib.store.schema import column_values, result_columns
from jaxvib.store.spec import ChunkRecord, PartSpec

# O_NONBLOCK: opening a FIFO for reading must not wait for a writer (it is then refused)
_READ_FLAGS = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)

METADATA_KEYS = (
    "jaxvib_version",
    "jaxvib_code",
    "model",
    "formulation",
    "rule",
    "study_hash",
    "seed",
    "chunk",
    "start",
    "stop",
)
CHECKED_KEYS = ("model", "formulation", "rule", "seed", "chunk", "start", "stop")


@functools.cache
def code_fingerprint() -> str:
    """sha256 (16 hex digits) of jaxvib's own source and data files.

    The version string does not change with an editable install or a local patch, yet the
    rows can (a changed assembly changes the last bits); the fingerprint on every part, and
    the workers' check against the client's, make such a mix visible.
    """
    digest = hashlib.sha256()
    for root in (Path(__file__).parents[1], Path(str(files("jaxvib.data")))):
        for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".toml")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def part_metadata(spec: PartSpec, chunk: int, start: int, stop: int) -> dict[str, str]:
    """Key-value metadata written on chunk ``chunk``'s part (all values strings)."""
    return {
        "jaxvib_version": _version.__version__,
        "jaxvib_code": code_fingerprint(),
        "model": spec.model,
        "formulation": spec.formulation,
        "rule": spec.rule,
        "study_hash": spec.study_hash,
        "seed": str(spec.seed),
        "chunk": str(chunk),
        "start": str(start),
        "stop": str(stop),
    }


def content_digest(data: bytes) -> str:
    """sha256 (hex) of a part's bytes: recorded in the manifest when the part is committed."""
    return hashlib.sha256(data).hexdigest()


def write_part(out_dir: Path, chunk: int, table, metadata: dict[str, str], *, guard=None) -> str:
    """Write ``table`` as chunk ``chunk``'s part atomically; returns its
    :func:`content_digest`, which the manifest records (the reader checks it). ``guard``:
    see :func:`~jaxvib.store.atomic.write_bytes`."""
    data = parquet_bytes(table, metadata)
    write_bytes(Path(out_dir) / part_name(chunk), data, guard=guard)
    return content_digest(data)


def open_regular(path: Path):
    """``path`` opened for binary reading; :class:`StoreError` naming it if it is a symbolic
    link or not a regular file (a FIFO would block the reader, a link leads outside the
    directory)."""
    path = Path(path)
    try:
        fd = os.open(path, _READ_FLAGS)
    except OSError as exc:
        if os.path.islink(path):
            raise StoreError(f"{path}: is a symbolic link; only regular files are read") from None
        raise StoreError(f"{path}: cannot be opened ({exc.strerror})") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise StoreError(f"{path}: is not a regular file (mode {stat.filemode(mode)})")
    return os.fdopen(fd, "rb")


def read_regular(path: Path) -> bytes:
    """All bytes of the regular file ``path`` (see :func:`open_regular`)."""
    with open_regular(path) as handle:
        return handle.read()


def part_digest(path: Path) -> str:
    """:func:`content_digest` of the part at ``path`` as it is on disk."""
    return content_digest(read_regular(path))


def _decoded(raw) -> dict[str, str]:
    """Key-value metadata as text; ValueError (UnicodeDecodeError) if a byte is not UTF-8."""
    return {k.decode(): v.decode() for k, v in (raw or {}).items()}


def read_part_metadata(path: Path) -> dict[str, str]:
    """The jaxvib key-value metadata of one part (raises if the footer is unreadable)."""
    with open_regular(path) as handle:
        meta = _decoded(pq.read_schema(handle).metadata)
    return {k: v for k, v in meta.items() if k in METADATA_KEYS}


def verify_part(
    path: Path, *, hashes, chunk: int, start: int, stop: int, columns, want=None, digest=None
):
    """(table, problem) of one part: the whole file read with page checksums verified, its
    metadata, rows, columns and sample ids checked. ``problem`` is None for a good part.

    ``hashes`` are the study hashes accepted (the study's, and those it grew from);
    ``want`` (optional) maps metadata keys to the values required; ``digest`` (optional) is
    the :func:`content_digest` the manifest recorded when the part was committed: a part
    rewritten since (even with valid checksums and metadata) is damaged.
    """
    try:
        data = read_regular(path)
    except StoreError as exc:
        return None, str(exc).removeprefix(f"{path}: ")
    try:
        # ParquetFile, not read_table: read_table imports pyarrow.dataset (and pandas). One
        # thread, no pre-buffering: Arrow's pool threads can abort the process at exit
        # (apache/arrow#34314), and a part is one chunk read from memory
        parquet = pq.ParquetFile(
            pa.BufferReader(data), page_checksum_verification=True, pre_buffer=False
        )
        table = parquet.read(use_threads=False)
        footer = parquet.metadata.metadata
    except Exception as exc:  # noqa: BLE001 - any read failure means "damaged"
        return None, f"unreadable ({type(exc).__name__}: {exc})"
    try:  # the footer's key-value metadata (what part_footer reads) and the Arrow schema's
        meta = _decoded(footer)
        _decoded(table.schema.metadata)
    except ValueError as exc:
        return None, f"metadata is not valid UTF-8 ({exc})"
    if meta.get("study_hash") not in hashes:
        return table, f"study_hash {str(meta.get('study_hash'))[:12]} is not this study's"
    expected = {"chunk": str(chunk), "start": str(start), "stop": str(stop), **(want or {})}
    for key, value in expected.items():
        if meta.get(key) != value:
            return table, f"metadata {key}={meta.get(key)!r}, expected {value!r}"
    if table.num_rows != stop - start:
        return table, f"{table.num_rows} rows, expected {stop - start}"
    names = list(columns)
    if table.column_names != names:
        return table, f"columns {table.column_names}, expected {names}"
    ids = column_values(table.column("sample_id"))
    if not np.array_equal(ids, np.arange(start, stop, dtype=np.int64)):
        return table, f"sample_id is not {start}..{stop - 1}"
    if digest is not None and content_digest(data) != digest:  # last: the other checks say more
        return table, (
            f"content (sha256 {content_digest(data)[:12]}) is not what was written "
            f"(sha256 {digest[:12]} recorded in the manifest)"
        )
    return table, None


def checked_part(
    path: Path, spec: PartSpec, chunk: int, start: int, stop: int, columns, hashes=None, digest=None
):
    """(table, problem) of the part at ``path`` for this chunk of the run (problem None if
    valid; see :func:`verify_part`). A part of another study (or a Parquet file without
    jaxvib's metadata) is one more problem: the caller sets it aside like any damaged part."""
    hashes = set(hashes or ()) | {spec.study_hash}
    want = {k: v for k, v in part_metadata(spec, chunk, start, stop).items() if k in CHECKED_KEYS}
    return verify_part(
        path,
        hashes=hashes,
        chunk=chunk,
        start=start,
        stop=stop,
        columns=columns,
        want=want,
        digest=digest,
    )


def check_part(
    path: Path, spec: PartSpec, chunk: int, start: int, stop: int, columns, hashes=None, digest=None
):
    """What is wrong with the part at ``path`` for this chunk of the run; None if valid
    (:func:`checked_part` without its rows)."""
    return checked_part(path, spec, chunk, start, stop, columns, hashes, digest)[1]


def part_footer(path: Path) -> tuple[dict[str, str], int] | None:
    """(metadata, rows) from the footer only (no data read); None if unreadable."""
    try:
        with open_regular(path) as handle:
            meta = pq.ParquetFile(handle).metadata
            return _decoded(meta.metadata), meta.num_rows
    except Exception:  # noqa: BLE001 - unreadable, not regular, or not UTF-8: no footer
        return None


def part_is_whole(path: Path, spec: PartSpec, chunk: int, start: int, stop: int, hashes=()) -> bool:
    """Cheap check from the footer: this chunk's metadata and row count."""
    footer = part_footer(path)
    if footer is None:
        return False
    raw, rows = footer
    ok_hash = raw.get("study_hash") in set(hashes) | {spec.study_hash}
    same = all(
        raw.get(k) == str(v) for k, v in (("chunk", chunk), ("start", start), ("stop", stop))
    )
    return ok_hash and same and rows == stop - start


def count_failed(path: Path) -> int:
    """Rows of one part that failed: status neither ``ok`` nor ``mixed`` (as
    :func:`jaxvib.store.schema.count_failed_rows` counts them when the part is written)."""
    with open_regular(path) as handle:
        parquet = pq.ParquetFile(handle, pre_buffer=False)
        status = parquet.read(columns=["status"], use_threads=False).column("status").to_pylist()
    return int(np.count_nonzero(~usable(np.array(status, dtype=object))))


def write_chunk(
    out_dir: Path,
    spec: PartSpec,
    chunk: int,
    start: int,
    stop: int,
    table,
    failed: int,
    t0: float,
    *,
    guard=None,
) -> ChunkRecord:
    """Write ``table`` as the chunk's part (its metadata from ``spec``) and say so; ``failed``:
    its rows failed (neither ok nor mixed); ``t0``: when the chunk's work began
    (``time.perf_counter``); ``guard``: see :func:`~jaxvib.store.atomic.write_bytes`."""
    meta = part_metadata(spec, chunk, start, stop)
    digest = write_part(out_dir, chunk, table, meta, guard=guard)
    seconds = time.perf_counter() - t0
    return ChunkRecord(chunk, start, stop, failed, False, seconds, digest, os.getpid())


def kept_chunk(out_dir: Path, spec: PartSpec, chunk: int, start: int, stop: int):
    """The record of the chunk's part already in ``out_dir`` if it is valid (a re-run task
    keeps it), else None."""
    path = Path(out_dir) / part_name(chunk)
    if not (path.exists() and part_is_whole(path, spec, chunk, start, stop)):
        return None
    if check_part(path, spec, chunk, start, stop, result_columns(spec)) is not None:
        return None
    return ChunkRecord(
        chunk, start, stop, count_failed(path), True, 0.0, part_digest(path), os.getpid()
    )


def set_aside(path: Path) -> Path:
    """Move a damaged part to ``DIR/_jaxvib/bad/NAME.bad`` (kept for inspection)."""
    path = Path(path)
    check_run_dirs(path.parent)
    bad = path.parent / BAD_DIR
    bad.mkdir(parents=True, exist_ok=True)
    check_run_dirs(path.parent)  # also if a link was planted while it was made
    target = bad / f"{path.name}.bad"
    n = 1
    while target.exists():  # keep every earlier copy too
        target = bad / f"{path.name}.bad{n}"
        n += 1
    os.replace(path, target)
    return target


def stale_temporaries(out_dir: Path) -> list[Path]:
    """Temporaries of parts (in ``out_dir``) and of the manifest (in ``out_dir/_jaxvib``)
    left by a dead process of this host (or this one)."""
    out_dir = Path(out_dir)
    found = []
    for folder, names in ((out_dir, ("part-",)), (out_dir / RUN_DIR, ("manifest.parquet",))):
        if not folder.is_dir() or folder.is_symlink():
            continue
        for tmp in sorted(folder.glob(".*.tmp")):
            match = TEMPORARY_RE.match(tmp.name)
            if match and match.group("name").startswith(names) and owner_is_dead(tmp.name):
                found.append(tmp)
    return found


def remove_temporaries(out_dir: Path) -> list[str]:
    """Delete the :func:`stale_temporaries`; their names. A live writer's are kept."""
    removed = []
    for tmp in stale_temporaries(out_dir):
        tmp.unlink(missing_ok=True)
        removed.append(tmp.name)
    return removed
