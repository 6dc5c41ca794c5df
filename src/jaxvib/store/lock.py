"""One writer per results directory: an exclusive ``flock`` on ``DIR/_jaxvib/lock``.

Hand-written (a dozen lines) because the stdlib has no named, holder-reporting file lock and
``filelock`` would be a new dependency for the same ``fcntl.flock`` call. The lock file
stays empty (polars skips empty files); the holder records its PID and host in the manifest
it writes at once, so a refused run names who holds the lock. The kernel drops the lock when
the holder's process dies (kill -9 included), so no stale lock remains. Worker processes of
the holder (a process pool, Dask workers) write parts under it without taking it.
"""

from __future__ import annotations

import fcntl
import os
import socket
import time
from datetime import UTC, datetime
from pathlib import Path

from jaxvib.store.layout import RUN_DIR, StoreError, check_run_dirs
from jaxvib.store.manifest import read_manifest

LOCK_NAME = "lock"


class LockedError(StoreError):
    """Another run holds the directory's lock; the message names its PID and host."""


# A holder records itself in the manifest just after taking the lock (after the resume scan
# on a directory it grows); a run refused in that gap waits this long to name it.
HOLDER_WAIT_S = 2.0


def _recorded_holder(out_dir: Path) -> str | None:
    """The live writer the manifest records, or None."""
    try:
        writer = (read_manifest(out_dir) or {}).get("writer") or {}
        pid, host = int(writer["pid"]), str(writer["host"])
    except (StoreError, KeyError, TypeError, ValueError):
        return None
    if host == socket.gethostname():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return None
        except PermissionError:
            pass
    return f"PID {pid} on host {host} (since {writer.get('since', '?')})"


def _holder(out_dir: Path, patience: float = HOLDER_WAIT_S) -> str:
    """Who holds the lock, from the writer the manifest records (if it is still alive),
    waiting up to ``patience`` s for a holder that has just taken it to record itself."""
    deadline = time.monotonic() + patience
    while (who := _recorded_holder(out_dir)) is None and time.monotonic() < deadline:
        time.sleep(0.1)
    return who or "a process that has not recorded itself yet"


# How long ``wait=True`` waits for another writer by default, and at most: every wait is
# bounded; a run of 10^7 designs takes tens of minutes on two cores.
WAIT_DEFAULT_S = 3600.0
WAIT_MAX_S = 7 * 24 * 3600.0


class RunLock:
    """``with RunLock(out_dir, wait=False):`` hold the directory's writer lock.

    ``wait=False`` refuses at once with :class:`LockedError` if it is held; ``wait=True``
    waits for it, at most ``timeout`` s (default :data:`WAIT_DEFAULT_S`, at most
    :data:`WAIT_MAX_S`). Creates ``DIR/_jaxvib/``.
    """

    def __init__(self, out_dir: Path, *, wait: bool = False, timeout: float | None = None):
        self.path = Path(out_dir) / RUN_DIR / LOCK_NAME
        if timeout is not None and not 0.0 <= timeout <= WAIT_MAX_S:
            raise ValueError(f"lock timeout must be in [0, {WAIT_MAX_S:.0f}] s; got {timeout!r}")
        self.wait, self.timeout = wait, WAIT_DEFAULT_S if timeout is None else float(timeout)
        self.fd: int | None = None

    def acquire(self) -> RunLock:
        check_run_dirs(self.path.parents[1])
        self.path.parent.mkdir(parents=True, exist_ok=True)
        check_run_dirs(self.path.parents[1])  # a link planted between the check and mkdir
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
        deadline = time.monotonic() + self.timeout
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if not self.wait or time.monotonic() > deadline:
                    os.close(fd)
                    who = _holder(self.path.parents[1])
                    waited = f" after waiting {self.timeout:g} s" if self.wait else ""
                    raise LockedError(
                        f"{self.path.parents[1]}: another jaxvib run writes here{waited}: "
                        f"{who}; wait for it to end or use another output directory"
                    ) from None
                time.sleep(0.2)
        self.fd = fd
        self.since = datetime.now(UTC).isoformat(timespec="seconds")
        return self

    def release(self) -> None:
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
