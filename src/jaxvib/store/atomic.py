"""Atomic file writes: a unique, exclusive temporary beside the target, fsync, rename, fsync dir.

Hand-written because no library does all of it: pyarrow writes straight to the final name,
and ``tempfile`` follows no naming scheme a resume scan can recognise. The temporary is
``.NAME.HOST.PID.RANDOM.tmp`` in the target's directory, opened with ``O_CREAT | O_EXCL |
O_NOFOLLOW`` so a planted file or symlink of that name makes the write fail instead of being
followed; the PID in the name lets a later run tell its own or a dead process's leftovers
(:func:`temporary_owner`) from a live writer's.
"""

from __future__ import annotations

import os
import re
import secrets
import socket
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

TEMPORARY_RE = re.compile(
    r"^\.(?P<name>.+)\.(?P<host>[A-Za-z0-9-]+)\.(?P<pid>\d+)\.(?P<tag>[0-9a-f]{8})\.tmp$"
)
_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)


def host_tag() -> str:
    """This host's name as it appears in temporaries (letters, digits and '-' only)."""
    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname()) or "host"


def temporary_path(path: Path) -> Path:
    """A fresh temporary name beside ``path``: ``.NAME.HOST.PID.RANDOM.tmp``."""
    path = Path(path)
    tag = f"{host_tag()}.{os.getpid()}.{secrets.token_hex(4)}"
    return path.with_name(f".{path.name}.{tag}.tmp")


def temporary_owner(name: str) -> tuple[str, int] | None:
    """(host, PID) of the writer encoded in a temporary's name; None if it is not ours."""
    match = TEMPORARY_RE.match(name)
    return (match.group("host"), int(match.group("pid"))) if match else None


def owner_is_dead(name: str) -> bool:
    """True only if the temporary ``name`` was written on this host by a process that no
    longer exists (or by this one); a temporary of another host is never dead."""
    owner = temporary_owner(name)
    if owner is None or owner[0] != host_tag():
        return False
    if owner[1] == os.getpid():
        return True  # this process's own leftover from an earlier, failed write
    try:
        os.kill(owner[1], 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, someone else's
        return False
    return False


def fsync_dir(path: Path) -> None:
    """fsync a directory, so a rename inside it survives a crash."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _open_exclusive(path: Path) -> tuple[Path, int]:
    for _ in range(16):  # a clash of 32 random bits in one PID is not expected at all
        tmp = temporary_path(path)
        try:
            return tmp, os.open(tmp, _FLAGS, 0o644)
        except FileExistsError:
            continue
    raise FileExistsError(f"{path}: could not create a unique temporary beside it")


def _commit(tmp: Path, path: Path, fd: int, guard=None) -> Path:
    os.fsync(fd)
    os.close(fd)
    if guard is not None:  # the last moment before the file is there: nothing to undo after
        try:
            guard()
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    os.replace(tmp, path)
    fsync_dir(path.parent)
    return path


def write_bytes(path: Path, data: bytes, *, guard=None) -> Path:
    """Write ``data`` to ``path`` atomically (exclusive unique temporary, fsync, rename).

    ``guard()`` (optional) is called just before the rename; if it raises, the temporary is
    removed and nothing is committed (a pool worker so checks that its parent still runs)."""
    path = Path(path)
    tmp, fd = _open_exclusive(path)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
    except BaseException:
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise
    return _commit(tmp, path, fd, guard)


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; see :func:`write_bytes`."""
    return write_bytes(path, text.encode("utf-8"))


def _text(value: bytes | str) -> str:
    return value.decode() if isinstance(value, bytes) else value


def parquet_bytes(table, metadata: dict[str, str] | None = None) -> bytes:
    """An Arrow ``table`` as Parquet bytes: zstd, page checksums (which the verified reader
    checks), ``metadata`` (str -> str) merged into the schema's key-value metadata.

    Only columns that are not floating point get a dictionary page: a float column's values
    are nearly all distinct, so building its dictionary is work the writer throws away (it
    falls back to plain encoding) and the file comes out larger."""
    if metadata:
        old = {_text(k): _text(v) for k, v in (table.schema.metadata or {}).items()}
        table = table.replace_schema_metadata({**old, **metadata})
    coded = [f.name for f in table.schema if not pa.types.is_floating(f.type)]
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd", write_page_checksum=True, use_dictionary=coded)
    return sink.getvalue().to_pybytes()


def write_table(path: Path, table, metadata: dict[str, str] | None = None) -> Path:
    """Write an Arrow ``table`` as Parquet at ``path`` atomically (:func:`parquet_bytes`,
    :func:`write_bytes`); returns ``path``."""
    return write_bytes(path, parquet_bytes(table, metadata))
