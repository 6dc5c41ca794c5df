"""The compile cache's files, checked: every entry jaxvib keeps in its compile cache (the
traced programs of :mod:`jaxvib.evaluate.programs` and JAX's compiled executables) is sealed
with a sha256 over its file name and content, read only as a regular file and without
blocking, and written atomically.

A sealed entry is ``MAGIC + sha256(MAGIC, name, payload) + payload``. The digest covers the
name, so an entry copied over another entry's name (another study's program, another
module's executable) fails as a damaged one does; the check is ccache's (every entry carries
a checksum of its content), not a signature: whoever can write the folder can also write a
valid seal (docs/trust.md says what that allows).

JAX writes its own entries through its ``LRUCache``: ``cache_path.exists()`` then
``read_bytes()`` (a FIFO at an entry's name blocks that read forever) and a plain
``write_bytes`` (a full disk leaves a truncated entry, which ``put`` then never replaces, as
an entry exists). :func:`install` has JAX use :class:`CheckedCache` for jaxvib's own cache
folder instead: the same ``<key>-cache`` files, sealed, read with :func:`read_entry` and
written with :func:`write_entry`. Nothing of this raises for the cache: an entry that is
missing, damaged, not a regular file or unreadable reads as absent (one warning line naming
it; the caller compiles again and replaces it), and a folder that cannot be written warns
once and the run goes on without storing.
"""

from __future__ import annotations

import errno
import hashlib
import hmac
import os
import stat
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

try:  # JAX's interface of a persistent cache (get, put); any object with both would do
    from jax._src.compilation_cache_interface import CacheInterface
except ImportError:  # pragma: no cover - another JAX layout
    CacheInterface = object  # type: ignore[misc,assignment]

MAGIC = b"jaxvib-sealed-1\n"
_DIGEST = 32
# JAX's own entry suffix (its LRUCache's): `jaxvib cache info` counts entries by it
JAX_SUFFIX = "-cache"
# No entry jaxvib writes comes near this (the default study's evaluator: about 1 MiB); a
# larger file at an entry's name is not read into memory.
MAX_ENTRY_BYTES = 256 * 2**20

_LOCAL = threading.local()
_WARNED: set = set()
_WARN_LOCK = threading.Lock()
_CHECKED_DIRS: set[str] = set()


class CacheWarning(UserWarning):
    """A compile cache entry that was not used, or a cache that could not be written; the
    computation goes on (compiled again, or not stored)."""


def warn_once(key, text: str) -> None:
    """``text`` as one :class:`CacheWarning`, the first time this process meets ``key``."""
    with _WARN_LOCK:
        if key in _WARNED:
            return
        _WARNED.add(key)
    warnings.warn(text, CacheWarning, stacklevel=3)


def seal(name: str, payload: bytes) -> bytes:
    """``payload`` sealed under ``name`` (an entry's file name)."""
    return MAGIC + _digest(name, payload) + payload


def unseal(name: str, data: bytes) -> tuple[bytes | None, str]:
    """(payload, "") of a sealed entry of ``name``; (None, why) where ``data`` is not one."""
    head = len(MAGIC) + _DIGEST
    if not data.startswith(MAGIC):
        return None, "no jaxvib checksum (damaged, or not written by jaxvib)"
    payload = data[head:]
    stored = data[len(MAGIC) : head]
    if len(stored) < _DIGEST or not hmac.compare_digest(stored, _digest(name, payload)):
        return None, "checksum mismatch (damaged, truncated or another entry's content)"
    return payload, ""


def _digest(name: str, payload: bytes) -> bytes:
    return hashlib.sha256(MAGIC + name.encode() + b"\0" + payload).digest()


class NotRegularFile(OSError):
    """Something other than a regular file (a FIFO, socket, device, folder, link) at an
    entry's name."""


def read_regular(path: Path, limit: int = MAX_ENTRY_BYTES) -> bytes:
    """The bytes of the regular file ``path``, opened without following a link and without
    blocking (a FIFO opens at once and is refused, never read); :class:`NotRegularFile`
    otherwise, ``FileNotFoundError`` where there is nothing."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.ENXIO, errno.EISDIR):  # a link, socket, folder
            raise NotRegularFile(exc.errno, "not a regular file", str(path)) from None
        raise
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise NotRegularFile(errno.EINVAL, "not a regular file", str(path))
        if info.st_size > limit:
            raise NotRegularFile(errno.EFBIG, f"larger than {limit} bytes", str(path))
        with os.fdopen(fd, "rb", closefd=False) as fh:
            return fh.read(limit + 1)
    finally:
        os.close(fd)


def read_entry(path: Path) -> bytes | None:
    """The payload of the sealed entry at ``path``, or None: nothing there, or an entry that
    cannot be used (one warning line naming it; the caller computes it again and
    :func:`write_entry` replaces it)."""
    try:
        data = read_regular(path)
    except (FileNotFoundError, NotADirectoryError):  # nothing there (a write warns, if any)
        return None
    except OSError as exc:  # NotRegularFile included
        payload, why = None, exc.strerror or type(exc).__name__
    else:
        payload, why = unseal(path.name, data)
    if payload is None:
        text = f"compile cache entry {path}: {why}; computing it again and replacing it"
        warn_once(("read", str(path)), text)
    return payload


def write_entry(path: Path, payload: bytes) -> bool:
    """Seal ``payload`` and write it at ``path`` atomically (a temporary beside it, then a
    rename over whatever is there: a damaged entry, a FIFO, a link); False, after one warning
    line per folder, where the cache cannot be written (read-only, full, not a folder)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # a temporary left by a killed process of the same id is overwritten, a link at its
        # name is not followed
        flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0)
        with os.fdopen(os.open(tmp, flags | getattr(os, "O_CLOEXEC", 0), 0o644), "wb") as fh:
            fh.write(seal(path.name, payload))
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:  # never written, or its folder is not one
            pass
        why = exc.strerror or type(exc).__name__
        warn_once(
            ("write", str(path.parent)),
            f"compile cache {path.parent} cannot be written ({why}: {path.name}); "
            "computing without storing there",
        )
        return False
    return True


def writable(folder: Path) -> bool:
    """Whether entries can be written in ``folder`` (made if missing); False after the same
    one warning line per folder as :func:`write_entry`'s. A caller that cannot store what
    it computes need not compute it as for storing."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, "Permission denied", str(folder))
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        warn_once(
            ("write", str(folder)),
            f"compile cache {folder} cannot be written ({why}); computing without storing there",
        )
        return False
    return True


@contextmanager
def fresh() -> Iterator[None]:
    """Compiles in this block (on this thread) read nothing from jaxvib's compile cache: the
    known answers of :mod:`jaxvib.evaluate.programs` come from programs compiled so. What
    they compile is still written to the cache."""
    before = getattr(_LOCAL, "fresh", False)
    _LOCAL.fresh = True
    try:
        yield
    finally:
        _LOCAL.fresh = before


class CheckedCache(CacheInterface):
    """JAX's persistent cache interface over sealed ``<key>-cache`` files in ``path``; not
    capped (jaxvib never set JAX's ``jax_compilation_cache_max_size`` either)."""

    def __init__(self, path):
        self._path = Path(path)

    def get(self, key: str) -> bytes | None:
        if getattr(_LOCAL, "fresh", False):
            return None
        return read_entry(self._path / f"{key}{JAX_SUFFIX}")

    def put(self, key: str, value: bytes) -> None:
        write_entry(self._path / f"{key}{JAX_SUFFIX}", bytes(value))


def install(path: str) -> bool:
    """Have JAX keep the entries of its persistent cache folder ``path`` in a
    :class:`CheckedCache` (jaxvib's own folder; any other folder keeps JAX's LRUCache). Must
    run before JAX's first compile with ``path`` (JAX builds its cache object once); False
    where this JAX has no ``get_file_cache`` to wrap (then entries are JAX's, unchecked)."""
    try:
        from jax._src import compilation_cache
    except ImportError:  # pragma: no cover - another JAX layout
        return False
    original = getattr(compilation_cache, "get_file_cache", None)
    if original is None:  # pragma: no cover - another JAX layout
        return False
    _CHECKED_DIRS.add(str(path))
    if getattr(original, "_jaxvib", False):
        return True

    def get_file_cache(where: str):
        if str(where) in _CHECKED_DIRS:
            return CheckedCache(where), where
        return original(where)

    get_file_cache._jaxvib = True
    compilation_cache.get_file_cache = get_file_cache
    return True
