"""Parts: one Parquet file per chunk, its metadata, checks, and setting a damaged one aside."""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from jaxvib.store.atomic import owner_is_dead, write_table
from jaxvib.store.layout import BAD_DIR, StoreError, part_name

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


def _version() -> str:
    from jaxvib._version import __version__

    return __version__


@functools.cache
def code_fingerprint() -> str:
    """sha256 (16 hex digits) of jaxvib's own source and data files.

    The version string does not change with an editable install or a local patch, yet the
    rows can (a changed assembly changes the last bits); the fingerprint on every part, and
    the workers' check against the client's, make such a mix visible.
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


def write_part(out_dir: Path, chunk: int, table, metadata: dict[str, str]) -> Path:
    """Write ``table`` as chunk ``chunk``'s part atomically (:func:`atomic.write_table`)."""
    return write_table(Path(out_dir) / part_name(chunk), table, metadata)


def _decoded(raw) -> dict[str, str]:
    return {k.decode(): v.decode() for k, v in (raw or {}).items()}


def read_part_metadata(path: Path) -> dict[str, str]:
    """The jaxvib key-value metadata of one part (raises if the footer is unreadable)."""
    meta = _decoded(pq.read_schema(path).metadata)
    return {k: v for k, v in meta.items() if k in METADATA_KEYS}


def verify_part(path: Path, *, hashes, chunk: int, start: int, stop: int, columns, want=None):
    """(table, problem) of one part: the whole file read with page checksums verified, its
    metadata, rows, columns and sample ids checked. ``problem`` is None for a good part.

    ``hashes`` are the study hashes accepted (the study's, and those it grew from);
    ``want`` (optional) maps metadata keys to the values required.
    """
    try:
        table = pq.read_table(path, page_checksum_verification=True)
    except Exception as exc:  # noqa: BLE001 - any read failure means "damaged"
        return None, f"unreadable ({type(exc).__name__}: {exc})"
    meta = _decoded(table.schema.metadata)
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
    ids = table.column("sample_id").to_numpy()
    if not np.array_equal(ids, np.arange(start, stop, dtype=np.int64)):
        return table, f"sample_id is not {start}..{stop - 1}"
    return table, None


def check_part(path: Path, study, chunk: int, start: int, stop: int, columns, hashes=None):
    """What is wrong with the part at ``path`` for this chunk of ``study``; None if valid.

    Raises :class:`StoreError` if the part is whole but belongs to an unrelated study.
    """
    hashes = set(hashes or ()) | {study.content_hash()}
    want = {k: v for k, v in part_metadata(study, chunk, start, stop).items() if k in CHECKED_KEYS}
    table, problem = verify_part(
        path, hashes=hashes, chunk=chunk, start=start, stop=stop, columns=columns, want=want
    )
    if problem is not None and problem.startswith("study_hash"):
        raise StoreError(
            f"{path}: part belongs to study {problem.split()[1]}, not to this study "
            f"{study.content_hash()[:12]}; use another --out directory"
        )
    return problem


def part_footer(path: Path) -> tuple[dict[str, str], int] | None:
    """(metadata, rows) from the footer only (no data read); None if unreadable."""
    try:
        meta = pq.ParquetFile(path).metadata
    except Exception:  # noqa: BLE001
        return None
    return _decoded(meta.metadata), meta.num_rows


def part_is_whole(path: Path, study, chunk: int, start: int, stop: int, hashes=()) -> bool:
    """Cheap check from the footer: this chunk's metadata and row count."""
    footer = part_footer(path)
    if footer is None:
        return False
    raw, rows = footer
    ok_hash = raw.get("study_hash") in set(hashes) | {study.content_hash()}
    same = all(
        raw.get(k) == str(v) for k, v in (("chunk", chunk), ("start", start), ("stop", stop))
    )
    return ok_hash and same and rows == stop - start


def count_failed(path: Path) -> int:
    """Rows of one part whose status is not ``ok``."""
    status = pq.read_table(path, columns=["status"]).column("status").to_pylist()
    return sum(s != "ok" for s in status)


def set_aside(path: Path) -> Path:
    """Move a damaged part to ``DIR/_jaxvib/bad/NAME.bad`` (kept for inspection)."""
    path = Path(path)
    bad = path.parent / BAD_DIR
    bad.mkdir(parents=True, exist_ok=True)
    target = bad / f"{path.name}.bad"
    n = 1
    while target.exists():  # keep every earlier copy too
        target = bad / f"{path.name}.bad{n}"
        n += 1
    os.replace(path, target)
    return target


def stale_temporaries(out_dir: Path, alive: set[int] = frozenset()) -> list[Path]:
    """Part temporaries in ``out_dir`` left by a dead process of this host (or this one)."""
    return [
        tmp
        for tmp in sorted(Path(out_dir).glob(".part-*.parquet.*.tmp"))
        if owner_is_dead(tmp.name, alive)
    ]


def remove_temporaries(out_dir: Path, alive: set[int] = frozenset()) -> list[str]:
    """Delete the :func:`stale_temporaries`; their names. A live writer's are kept."""
    removed = []
    for tmp in stale_temporaries(out_dir, alive):
        tmp.unlink(missing_ok=True)
        removed.append(tmp.name)
    return removed
