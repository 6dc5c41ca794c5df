"""The manifest's journal: ``DIR/_jaxvib/journal.jsonl``, one line a chunk landed since the
manifest was last written.

Rewriting the whole manifest as each chunk lands costs a time that grows with the chunks
done; appending one line does not. Each manifest carries a fresh random ``journal`` token;
a line extends the manifest whose token it names, and only that one, so lines left by a run
that ended before the journal was cleared never count again. Each line carries a checksum of
its fields: a line torn by a crash, or changed, counts for nothing, and the part it named is
then one that nothing vouches for (set aside and recomputed by the next run, as a part
written just before a crash always was). The checksum guards against accidents, not against
someone who can write the directory (docs/trust.md).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from jaxvib.store.atomic import fsync_dir
from jaxvib.store.layout import RUN_DIR, StoreError
from jaxvib.store.parts import read_regular

JOURNAL_NAME = f"{RUN_DIR}/journal.jsonl"
LINE_BYTES = 256  # a line's size bound: a token, a chunk, its rows, a sha256 and the checksum
_FIELDS = ("journal", "chunk", "rows", "sha256")


def _checksum(entry: dict) -> str:
    body = json.dumps({k: entry[k] for k in _FIELDS}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(body.encode()).hexdigest()[:16]


def append(out_dir: Path, token: str, chunk: int, rows: int, digest: str) -> None:
    """Append (and fsync) the line that records chunk ``chunk``'s part (``rows`` rows, content
    digest ``digest``) to the manifest whose token is ``token``."""
    entry = {"journal": token, "chunk": int(chunk), "rows": int(rows), "sha256": str(digest)}
    line = json.dumps({**entry, "check": _checksum(entry)}, separators=(",", ":")) + "\n"
    path = Path(out_dir) / JOURNAL_NAME
    created = not os.path.lexists(path)
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    try:
        os.write(fd, line.encode())
        os.fsync(fd)
    finally:
        os.close(fd)
    if created:
        fsync_dir(path.parent)


def clear(out_dir: Path) -> None:
    """Remove the journal (its lines are in the manifest just written)."""
    path = Path(out_dir) / JOURNAL_NAME
    try:
        path.unlink()
    except FileNotFoundError:
        return
    fsync_dir(path.parent)


def read(out_dir: Path, token: str, n_chunks: int) -> tuple[dict[int, tuple[int, str]], list]:
    """(chunk -> (rows, digest) of each sound line extending the manifest ``token``, problems).

    A last line without its newline is a write a crash cut short: left out without a word.
    Any other line that does not parse or whose checksum fails is left out and named. A
    journal larger than ``n_chunks`` lines can be is refused whole (a :class:`StoreError`)."""
    path = Path(out_dir) / JOURNAL_NAME
    if not os.path.lexists(path):
        return {}, []
    size = path.lstat().st_size
    if size > LINE_BYTES * max(int(n_chunks), 1) * 2:
        raise StoreError(f"{path}: {size} bytes, more than {n_chunks} chunks' lines can be")
    lines = read_regular(path).split(b"\n")
    found, problems = {}, []
    for number, raw in enumerate(lines[:-1], start=1):  # the last piece has no newline
        entry = _entry(raw)
        if entry is None:
            problems.append(f"{path}: line {number} is damaged; the chunk it records is not")
        elif entry["journal"] == token:
            found[entry["chunk"]] = (entry["rows"], entry["sha256"])
    return found, problems


def _entry(raw: bytes) -> dict | None:
    """A line's fields, or None where it does not parse, has the wrong types or fails its
    checksum."""
    try:
        entry = json.loads(raw)
    except ValueError:
        return None
    if not isinstance(entry, dict) or set(entry) != {*_FIELDS, "check"}:
        return None
    types = (str, int, int, str)
    if not all(type(entry[k]) is t for k, t in zip(_FIELDS, types, strict=True)):
        return None
    return entry if entry["check"] == _checksum(entry) else None
