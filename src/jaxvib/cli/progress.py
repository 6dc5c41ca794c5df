"""The progress line of every long command: one helper, so every command reports alike.

On a terminal, a rich status line on stderr from the command's first second: the phase
(loading, compiling, computing, writing), and where the work has a count, done/total, the
rate and the ETA. Rate and ETA are taken over the whole run since the command started, compile
included: a rate measured from the first finished chunk on would promise an ETA the run does
not keep. When stderr is not a terminal (a log, a pipe, CI), nothing is drawn live and exactly
one line is printed at the end, so logs hold no carriage returns.
"""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress("run", unit="samples") as p: p.phase("compiling"); p.update(done, total)``.

    ``live=False`` (``--no-progress``) draws no live line even on a terminal; the final line
    is printed either way, on stderr, so ``--json`` on stdout stays clean."""

    def __init__(self, command: str, *, unit: str = "", live: bool = True, stream=None):
        self.command = command
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self.phase_name = "starting"
        self.done = 0
        self.total: int | None = None
        self._live = None
        self._task = None
        self._closed = False
        self.detail = ""  # appended to the final line (what ran where)
        if live and _is_terminal(self.stream):
            self._start_live()

    def _start_live(self) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            SpinnerColumn,
            TextColumn,
            TimeElapsedColumn,
        )
        from rich.progress import Progress as RichProgress

        self._live = RichProgress(
            SpinnerColumn(),
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[counts]}"),
            TimeElapsedColumn(),
            TextColumn("{task.fields[eta]}"),
            console=Console(file=self.stream),
            transient=True,
        )
        self._task = self._live.add_task(self._describe(), total=None, counts="", eta="")
        self._live.start()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(failed=exc_type is not None)

    def _describe(self) -> str:
        return f"{self.command}: {self.phase_name}"

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def rate(self) -> float:
        """Units per second over the whole run so far (0 before the first unit)."""
        elapsed = self.elapsed()
        return self.done / elapsed if elapsed > 0 and self.done else 0.0

    def eta(self) -> float | None:
        """Seconds left at the whole run's rate; None without a total or a first unit."""
        rate = self.rate()
        if self.total is None or rate <= 0:
            return None
        return max(self.total - self.done, 0) / rate

    def phase(self, name: str) -> None:
        """Name what the command does now (``loading``, ``compiling``, ``computing``...)."""
        self.phase_name = name
        self._refresh()

    def update(self, done: int, total: int | None = None) -> None:
        """``done`` of ``total`` units finished."""
        self.done = int(done)
        if total is not None:
            self.total = int(total)
        self._refresh()

    def _counts(self) -> tuple[str, str]:
        if self.total is None:
            return "", ""
        rate = self.rate()
        counts = f"{self.done}/{self.total} {self.unit}".rstrip()
        if rate:
            counts += f"  {rate:.3g} {self.unit or 'units'}/s"
        eta = self.eta()
        return counts, (f"ETA {_clock(eta)}" if eta is not None else "")

    def _refresh(self) -> None:
        if self._live is None:
            return
        counts, eta = self._counts()
        self._live.update(
            self._task,
            description=self._describe(),
            total=self.total,
            completed=self.done,
            counts=counts,
            eta=eta,
        )

    def final_line(self, failed: bool = False) -> str:
        """``run: done, 3000/3000 samples in 24.7 s (121 samples/s)``: the one line a log gets
        (rate over the whole command, loading and compile included)."""
        state = f"stopped while {self.phase_name}" if failed else "done"
        line = f"{self.command}: {state}"
        if self.total is not None:
            line += f", {self.done}/{self.total} {self.unit}".rstrip()
        line += f" in {self.elapsed():.1f} s"
        if self.rate():
            line += f" ({self.rate():.3g} {self.unit or 'units'}/s)"
        return f"{line}; {self.detail}" if self.detail else line

    def close(self, failed: bool = False) -> None:
        """Stop the live line and print the final one (once). A command that fails before any
        unit is done prints nothing here: its one ``error:`` line says all there is."""
        if self._closed:
            return
        self._closed = True
        if self._live is not None:
            self._live.stop()
        if failed and not self.done:
            return
        print(self.final_line(failed), file=self.stream, flush=True)


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    return f"{hours}:{rest // 60:02d}:{rest % 60:02d}"
