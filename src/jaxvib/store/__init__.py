"""A study's results on disk: a directory of Parquet parts, a manifest and the study file.

Layout of ``DIR`` (``pd.read_parquet(DIR)`` reads the parts and ignores the rest, because
pyarrow skips names starting with ``_`` or ``.``)::

    part-000000.parquet ...   one per chunk, rows sample_id start..stop-1
    _manifest.json            study hash, n_samples, chunk_size, chunks done (rows), version
    _study.toml               the study's canonical TOML (``Study.to_toml``)
    .part-000003.parquet.PID.tmp  a part being written by process PID (renamed when whole)
    .part-000003.parquet.bad  a part found corrupt, set aside (never deleted)

Every part is written to its temporary name, fsynced and renamed (``os.replace``), so a killed
run leaves only whole parts. Each carries key-value metadata (``jaxvib_version``, ``model``,
``formulation``, ``rule``, ``study_hash``, ``seed``, ``chunk``, ``start``, ``stop``) that
:func:`check_part` compares with the study before a resumed run trusts it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from jaxvib.store.atomic import write_table, write_text

MANIFEST_NAME = "_manifest.json"
STUDY_NAME = "_study.toml"
PART_RE = re.compile(r"^part-(\d{6})\.parquet$")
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


class StoreError(ValueError):
    """A results directory that cannot be used for this study; the message says why."""


def part_name(chunk: int) -> str:
    """File name of chunk ``chunk``'s part: ``part-000042.parquet``."""
    return f"part-{chunk:06d}.parquet"


def temporary_name(chunk: int, tag: str = "") -> str:
    """Hidden name a part is written under before it is renamed into place; ``write_part``
    tags it with the process id so two processes writing the same chunk never share it."""
    return f".{part_name(chunk)}.{tag}.tmp" if tag else f".{part_name(chunk)}.tmp"


def _version() -> str:
    from jaxvib import __version__

    return __version__


@functools.cache
def code_fingerprint() -> str:
    """sha256 (16 hex digits) of jaxvib's own source and data files.

    The version string does not change with an editable install or a local patch, yet the
    rows can (a changed assembly changes the last bits); the fingerprint on every part, and
    the distributed workers' check against the client's, make such a mix visible.
    """
    from importlib.resources import files

    digest = hashlib.sha256()
    for root in (Path(__file__).parents[1], Path(str(files("jaxvib.data")))):
        for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".toml")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def part_metadata(study, chunk: int, start: int, stop: int) -> dict[str, str]:
    """Key-value metadata written on chunk ``chunk``'s part (all values strings)."""
    return {
        "jaxvib_version": _version(),
        "jaxvib_code": code_fingerprint(),
        "model": study.model,
        "formulation": study.formulation,
        "rule": study.rule,
        "study_hash": study.content_hash(),
        "seed": str(study.seed),
        "chunk": str(chunk),
        "start": str(start),
        "stop": str(stop),
    }


def _text(value: bytes | str) -> str:
    return value.decode() if isinstance(value, bytes) else value


def write_part(out_dir: Path, chunk: int, table: pa.Table, metadata: dict[str, str]) -> Path:
    """Write ``table`` as chunk ``chunk``'s part atomically (:func:`atomic.write_table`)."""
    return write_table(Path(out_dir) / part_name(chunk), table, metadata)


def read_part_metadata(path: Path) -> dict[str, str]:
    """The jaxvib key-value metadata of one part (raises if the file is unreadable)."""
    raw = pq.read_schema(path).metadata or {}
    return {k.decode(): v.decode() for k, v in raw.items() if k.decode() in METADATA_KEYS}


def check_part(
    path: Path, study, chunk: int, start: int, stop: int, columns: Iterable[str]
) -> str | None:
    """What is wrong with the part at ``path`` for this chunk of ``study``; None if valid.

    Reads the whole file (with page checksums), so a truncated or damaged file is caught.
    Raises :class:`StoreError` if the part is whole but belongs to a different study.
    """
    try:
        table = pq.read_table(path, page_checksum_verification=True)
    except Exception as exc:  # noqa: BLE001 - any read failure means "corrupt"
        return f"unreadable ({type(exc).__name__}: {exc})"
    raw = table.schema.metadata or {}
    meta = {k.decode(): v.decode() for k, v in raw.items()}
    want = part_metadata(study, chunk, start, stop)
    if "study_hash" in meta and meta["study_hash"] != want["study_hash"]:
        raise StoreError(
            f"{path}: part belongs to study {meta['study_hash'][:12]}, not to this study "
            f"{want['study_hash'][:12]}; use another --out directory"
        )
    for key in ("model", "formulation", "rule", "study_hash", "seed", "chunk", "start", "stop"):
        if meta.get(key) != want[key]:
            return f"metadata {key}={meta.get(key)!r}, expected {want[key]!r}"
    if table.num_rows != stop - start:
        return f"{table.num_rows} rows, expected {stop - start}"
    names = list(columns)
    if table.column_names != names:
        return f"columns {table.column_names}, expected {names}"
    ids = table.column("sample_id").to_numpy()
    if not np.array_equal(ids, np.arange(start, stop, dtype=np.int64)):
        return f"sample_id is not {start}..{stop - 1}"
    return None


def part_is_whole(path: Path, study, chunk: int, start: int, stop: int) -> bool:
    """Cheap check from the footer only: this chunk's metadata and row count (no data read)."""
    try:
        meta = pq.ParquetFile(path).metadata
    except Exception:  # noqa: BLE001
        return False
    raw = {k.decode(): v.decode() for k, v in (meta.metadata or {}).items()}
    want = part_metadata(study, chunk, start, stop)
    same = all(raw.get(k) == want[k] for k in ("study_hash", "chunk", "start", "stop"))
    return same and meta.num_rows == stop - start


def count_failed(path: Path) -> int:
    """Rows of one part whose status is not ``ok``."""
    status = pq.read_table(path, columns=["status"]).column("status").to_pylist()
    return sum(s != "ok" for s in status)


def set_aside(path: Path) -> Path:
    """Rename a corrupt part to a hidden ``.NAME.bad`` (kept for inspection, ignored on read)."""
    path = Path(path)
    target = path.with_name(f".{path.name}.bad")
    n = 1
    while target.exists():  # keep every earlier copy too
        target = path.with_name(f".{path.name}.bad{n}")
        n += 1
    os.replace(path, target)
    return target


def remove_temporaries(out_dir: Path) -> list[str]:
    """Delete parts left half-written by a killed run (``.part-*.parquet*.tmp``); their names.

    Call it only while no other process writes into ``out_dir``."""
    removed = []
    for tmp in sorted(Path(out_dir).glob(".part-*.parquet*.tmp")):
        tmp.unlink()
        removed.append(tmp.name)
    return removed


def part_files(out_dir: Path) -> dict[int, Path]:
    """chunk id -> path of every ``part-NNNNNN.parquet`` in ``out_dir``."""
    found = {}
    for path in Path(out_dir).iterdir():
        match = PART_RE.match(path.name)
        if match:
            found[int(match.group(1))] = path
    return dict(sorted(found.items()))


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def read_manifest(out_dir: Path) -> dict | None:
    """The directory's manifest, or None if it has none; a broken one raises StoreError."""
    path = Path(out_dir) / MANIFEST_NAME
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise StoreError(f"{path}: cannot read the manifest ({exc})") from None


def write_manifest(
    out_dir: Path, study, chunks: dict[int, int], *, n_chunks: int, created: str | None = None
) -> dict:
    """Write ``_manifest.json`` atomically; ``chunks`` maps each chunk done to its row count."""
    out_dir = Path(out_dir)
    manifest = {
        "study_hash": study.content_hash(),
        "n_samples": int(study.n_samples),
        "chunk_size": int(study.chunk_size),
        "n_chunks": int(n_chunks),
        "chunks_done": {str(c): int(r) for c, r in sorted(chunks.items())},
        "complete": len(chunks) == n_chunks,
        "jaxvib_version": _version(),
        "created": created or _now(),
        "updated": _now(),
    }
    write_text(out_dir / MANIFEST_NAME, json.dumps(manifest, indent=2) + "\n")
    return manifest


def open_directory(study, out_dir: Path, *, n_chunks: int) -> dict:
    """Create or reopen ``out_dir`` for ``study``; refuse a directory of a different study.

    Writes ``_study.toml`` and the manifest of a new directory; returns the manifest.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise StoreError(f"{out_dir}: exists and is not a directory")
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = read_manifest(out_dir)
    digest = study.content_hash()
    if manifest is not None:
        old_hash, old_chunk = manifest.get("study_hash"), manifest.get("chunk_size")
        if old_hash != digest or old_chunk != study.chunk_size:
            raise StoreError(
                f"{out_dir} holds a different study (hash {str(old_hash)[:12]}, chunk_size "
                f"{old_chunk}); this study has hash {digest[:12]}, chunk_size "
                f"{study.chunk_size}; refusing to mix them: use another --out directory"
            )
    else:
        stray = [
            p.name
            for p in out_dir.iterdir()
            if not p.name.startswith((".", "_")) and not PART_RE.match(p.name)
        ]
        if stray:
            raise StoreError(
                f"{out_dir} is not a jaxvib results directory (it holds {', '.join(stray[:5])}); "
                "use an empty or new --out directory"
            )
    study_file = out_dir / STUDY_NAME
    if not study_file.exists():
        write_text(study_file, study.to_toml())
    if manifest is None:
        manifest = write_manifest(out_dir, study, {}, n_chunks=n_chunks)
    return manifest


def read_results(out_dir: Path, columns: list[str] | None = None):
    """All rows of a results directory as a pandas DataFrame, sorted by ``sample_id``."""
    out_dir = Path(out_dir)
    parts = part_files(out_dir)
    if not parts:
        raise StoreError(f"{out_dir}: no result parts (part-*.parquet) found")
    table = pq.read_table([str(p) for p in parts.values()], columns=columns)
    frame = table.to_pandas()
    if "sample_id" in frame:
        frame = frame.sort_values("sample_id", kind="stable").reset_index(drop=True)
    return frame
