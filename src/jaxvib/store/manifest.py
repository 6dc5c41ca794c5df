"""The manifest of a results directory: ``DIR/_jaxvib/manifest.parquet``.

A zero-row Parquet file of the run's row schema (see :mod:`jaxvib.store.layout` for why not
JSON beside the parts) whose key-value metadata holds ``jaxvib.manifest`` (JSON: study hash,
the hashes it grew from, n_samples, chunk_size, chunks done and the sha256 of each one's
part as written, the chunks whose parts are ``unverified``, complete, version,
created/updated, the writer's PID and host, the token of its journal) and ``jaxvib.study``
(the study's TOML, with ``output_dir`` set to the directory itself). The chunks that land
between two writes are appended to its journal (:mod:`jaxvib.store.journal`) and read back
with it: :func:`read_manifest` returns the manifest with its journal's chunks. A missing or
damaged manifest is rebuilt from the parts, whose metadata carry the study hash
(:func:`rebuild_from_parts`); the parts it adopts so are ``unverified``: their digests are
recorded from the files as found, which says they have not changed since, never that they
are what jaxvib wrote. Only recomputing their rows (``jaxvib verify``) or the part (a run)
makes them verified again.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from jaxvib import _version
from jaxvib.store import journal
from jaxvib.store.atomic import write_table
from jaxvib.store.layout import MANIFEST_NAME, StoreError, part_files
from jaxvib.store.parts import open_regular, part_footer
from jaxvib.store.schema import result_schema
from jaxvib.store.spec import RunSpec

MANIFEST_KEY = "jaxvib.manifest"
STUDY_KEY = "jaxvib.study"


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def write_manifest(
    out_dir: Path,
    spec: RunSpec,
    chunks: dict[int, int],
    *,
    n_chunks: int,
    created: str | None = None,
    grown_from: list[str] | tuple = (),
    since: str | None = None,
    digests: dict[int, str] | None = None,
    unverified=(),
) -> dict:
    """Write the manifest atomically; ``chunks`` maps each chunk done to its row count,
    ``digests`` each to its part's content digest (sha256 of its bytes as written, which the
    verified reader checks); ``unverified``: the chunks done whose digest was taken from a
    part found on disk, not recorded when it was written (see the module doc); ``since``:
    when this writer took the directory's lock. The journal it folds in is then removed."""
    out_dir = Path(out_dir)
    manifest = {
        "study_hash": spec.study_hash,
        "grown_from": list(grown_from),
        "n_samples": int(spec.n_samples),
        "chunk_size": int(spec.chunk_size),
        "n_chunks": int(n_chunks),
        "chunks_done": {str(c): int(r) for c, r in sorted(chunks.items())},
        "digests": {str(c): str(digests[c]) for c in sorted(chunks) if c in (digests or {})},
        "unverified": sorted(int(c) for c in unverified if c in chunks),
        "complete": len(chunks) == n_chunks,
        "jaxvib_version": _version.__version__,
        "created": created or _now(),
        "updated": _now(),
        "writer": {"pid": os.getpid(), "host": socket.gethostname(), "since": since or _now()},
        "journal": secrets.token_hex(8),
    }
    table = pa.Table.from_batches([], schema=result_schema(spec.part))
    (out_dir / MANIFEST_NAME).parent.mkdir(parents=True, exist_ok=True)
    meta = {MANIFEST_KEY: json.dumps(manifest), STUDY_KEY: spec.study_toml}
    write_table(out_dir / MANIFEST_NAME, table, meta)
    journal.clear(out_dir)
    return manifest


def _metadata(out_dir: Path) -> dict[str, str] | None:
    path = Path(out_dir) / MANIFEST_NAME
    if not os.path.lexists(path):
        return None
    with open_regular(path) as handle:
        raw = pq.read_schema(handle).metadata or {}
    return {k.decode(): v.decode() for k, v in raw.items()}


def read_manifest(out_dir: Path) -> dict | None:
    """The directory's manifest; None if it has none; :class:`StoreError` if it is damaged."""
    path = Path(out_dir) / MANIFEST_NAME
    try:
        meta = _metadata(out_dir)
        if meta is None:
            return None
        manifest = json.loads(meta[MANIFEST_KEY])
        if not isinstance(manifest, dict) or "study_hash" not in manifest:
            raise ValueError("no study_hash")
        return _with_journal(out_dir, manifest)
    except (OSError, ValueError, KeyError) as exc:
        raise StoreError(f"{path}: damaged manifest ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # noqa: BLE001 - pyarrow raises its own errors on garbage
        raise StoreError(f"{path}: damaged manifest ({type(exc).__name__}: {exc})") from None


def _with_journal(out_dir: Path, manifest: dict) -> dict:
    """``manifest`` with the chunks its journal recorded since it was written; the lines the
    journal could not vouch for named in ``journal_problems``."""
    token = manifest.get("journal")
    if not isinstance(token, str):  # written before journals, or by hand: nothing extends it
        return manifest
    n_chunks = manifest.get("n_chunks")
    landed, problems = journal.read(out_dir, token, n_chunks if isinstance(n_chunks, int) else 0)
    if not landed and not problems:
        return manifest
    done = dict(manifest.get("chunks_done") or {})
    digests = dict(manifest.get("digests") or {})
    for chunk, (rows, digest) in landed.items():
        done[str(chunk)], digests[str(chunk)] = rows, digest
    unverified = [c for c in manifest.get("unverified") or () if c not in landed]
    return {
        **manifest,
        "chunks_done": dict(sorted(done.items(), key=lambda kv: int(kv[0]))),
        "digests": dict(sorted(digests.items(), key=lambda kv: int(kv[0]))),
        "unverified": unverified,
        "complete": len(done) == manifest.get("n_chunks"),
        "journal_problems": problems,
    }


def read_study_text(out_dir: Path) -> str | None:
    """The TOML of the study that made the run (None without a readable manifest)."""
    try:
        meta = _metadata(out_dir)
    except Exception:  # noqa: BLE001
        return None
    return None if meta is None else meta.get(STUDY_KEY)


def rebuild_from_parts(out_dir: Path) -> dict | None:
    """A manifest-like record from the parts' footers: the study hash most parts carry,
    the chunks done and their rows; None if there are no readable parts."""
    hashes: Counter = Counter()
    done: dict[str, int] = {}
    for chunk, path in part_files(out_dir).items():
        footer = part_footer(path)
        if footer is None or "study_hash" not in footer[0]:
            continue
        hashes[footer[0]["study_hash"]] += 1
        done[str(chunk)] = footer[1]
    if not hashes:
        return None
    (digest, _), *others = hashes.most_common()
    return {
        "study_hash": digest,
        "other_hashes": [h for h, _ in others],
        "chunks_done": done,
        "rebuilt": True,
    }
