"""The progress line of every long command: one contract, drawn once with rich.

On a terminal, one live line on stderr from the command's first second::

    morris: evaluating ━━━━━━━━━━━━━━         112/200 trajectories  41.2/s  ETA 2.1 s  0:09

the command and its phase (``compiling``, ``evaluating``, ``writing`` ...), and where the
work has a count, a bar, done/total in the command's own unit, the rate and the ETA, then the
time since the command started. Compilation is a phase of its own: a phase whose name starts
with ``compiling`` counts no rate, and the rate and ETA after it are measured from the moment
it ended (the first chunk of ``run``, whose evaluation includes the compile, counts as
compiling), so an ETA is the pace of the work itself. A new total starts a new rate. The line
is cut to the terminal's width and never wider than 80 columns. When stderr is not a terminal
(a log, a pipe, CI), or with ``--no-progress``, nothing is drawn live and exactly one line is
printed at the end, so logs hold no carriage returns.

The analyses report through a plain callback ``progress(phase, done, total)``
(:meth:`Progress.step`): they never print.
"""

from __future__ import annotations

import sys
import time

WIDTH = 80  # the widest line drawn, whatever the terminal
BAR = 12  # columns of the bar
COMPILING = "compiling"  # a phase named so (or starting so) is compilation: no rate, no ETA
MIN_REFRESH_S = 0.1  # redraws forced by updates at most this often (rich also ticks at 10 Hz)


class Progress:
    """``with Progress("run", unit="designs") as p: p.step("compiling", 0, n); ...``.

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
        self.compile_s = 0.0  # time spent in compiling phases, for the final line
        self._base = (0.0, 0)  # (elapsed, done) the current rate is measured from
        self._phase_t = 0.0
        self._live = None
        self._task = None
        self._drawn = 0.0
        self._closed = False
        self.detail = ""  # appended to the final line (what ran where)
        if live and _is_terminal(self.stream):
            self._start_live()

    def _start_live(self) -> None:
        from rich.console import Console
        from rich.progress import Progress as RichProgress

        console = Console(file=self.stream, highlight=False)
        self._live = RichProgress(
            _line_column(self), console=console, transient=True, refresh_per_second=10
        )
        self._task = self._live.add_task(self.command, total=None)
        self._live.start()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(failed=exc_type is not None)

    def __call__(self, phase: str, done: int = 0, total: int | None = None) -> None:
        """The analyses' callback: :meth:`step`."""
        self.step(phase, done, total)

    def note(self, line: str) -> None:
        """Print ``line`` on stderr above the live line (as is, without one)."""
        if self._live is not None:
            self._live.console.print(line, markup=False, highlight=False, soft_wrap=True)
        else:
            print(line, file=self.stream, flush=True)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def compiling(self) -> bool:
        return self.phase_name.startswith(COMPILING)

    def step(self, phase: str, done: int, total: int | None = None) -> None:
        """``done`` of ``total`` units finished (None: a count without a known total), in
        ``phase``: the count first, then the phase, so a step that ends a compiling phase
        starts the next phase's rate after it."""
        total = None if total is None else int(total)
        recount = total != self.total
        self.done, self.total = int(done), total
        self.phase(phase, recount=recount)

    def phase(self, name: str, *, recount: bool = False) -> None:
        """Name what the command does now. The rate restarts when a compiling phase begins or
        ends, or with ``recount`` (a new total: the units counted are others)."""
        now = self.elapsed()
        if name != self.phase_name:
            was_compiling = self.compiling()
            if was_compiling:
                self.compile_s += now - self._phase_t
            self.phase_name = name
            self._phase_t = now
            recount = recount or was_compiling or self.compiling()
        if recount:
            self._base = (now, self.done)
        self._refresh(force=True)

    def update(self, done: int, total: int | None = None) -> None:
        """``done`` of ``total`` units finished, in the current phase."""
        self.done = int(done)
        if total is not None:
            self.total = int(total)
        if self.compiling():  # the count made while compiling is where the work's rate starts
            self._base = (self.elapsed(), self.done)
        self._refresh()

    def rate(self) -> float:
        """Units per second since the last compile (or the last new total), 0 while compiling
        or before a unit was done since."""
        t_base, done_base = self._base
        seconds = self.elapsed() - t_base
        if self.compiling() or seconds <= 0 or self.done <= done_base:
            return 0.0
        return (self.done - done_base) / seconds

    def eta(self) -> float | None:
        """Seconds left at :meth:`rate`; None without a total or a rate."""
        rate = self.rate()
        if self.total is None or rate <= 0:
            return None
        return max(self.total - self.done, 0) / rate

    def line(self, width: int = WIDTH) -> str:
        """The live line as text (no markup), at most ``min(width, WIDTH)`` columns."""
        width = min(int(width), WIDTH) - 1  # the last column: a terminal may wrap on it
        tail = []
        if self.total is not None:
            filled = round(BAR * min(self.done / self.total, 1.0)) if self.total else BAR
            tail.append("━" * filled + " " * (BAR - filled))
            tail.append(f"{self.done}/{self.total} {self.unit}".rstrip())
            if self.rate():
                tail.append(f"{_number(self.rate())}/s")
            eta = self.eta()
            if eta is not None:
                tail.append(f"ETA {_clock(eta)}")
        elif self.done:  # a count with no total: no bar, no ETA
            tail.append(f"{self.done} {self.unit}".rstrip())
            if self.rate():
                tail.append(f"{_number(self.rate())}/s")
        tail.append(_clock(self.elapsed(), always_minutes=True))
        right = "  ".join(tail)
        left = f"{self.command}: {self.phase_name}"
        room = width - len(right) - 1
        if room < len(left):
            left = left[: max(room - 1, 0)] + "…" if room > 1 else ""
        return f"{left:<{max(room, 0)}} {right}"[:width]

    def _refresh(self, force: bool = False) -> None:
        if self._live is None:
            return
        now = time.perf_counter()
        if force or now - self._drawn >= MIN_REFRESH_S:
            self._drawn = now
            self._live.refresh()

    def final_line(self, failed: bool = False) -> str:
        """``run: done, 3000/3000 samples in 24.7 s (start-up 5.1 s; 155/s after it, 121/s
        overall)``: the one line a log gets. ``start-up`` is the time in compiling phases:
        the imports the work needs, tracing and compiling (or, from a warm cache, loading and
        checking the compiled programs) and the first step they include, so a warm run that
        compiles nothing still shows what it waited for. Then :meth:`rate`'s pace after it,
        and the whole command's."""
        state = f"stopped while {self.phase_name}" if failed else "done"
        line = f"{self.command}: {state}"
        if self.total is not None:
            line += f", {self.done}/{self.total} {self.unit}".rstrip()
        elif self.done:
            line += f", {self.done} {self.unit}".rstrip()
        line += f" in {self.elapsed():.1f} s"
        notes = []
        if self.compiling():
            self.compile_s += self.elapsed() - self._phase_t
            self._phase_t = self.elapsed()
        if self.compile_s >= 0.05:
            notes.append(f"start-up {self.compile_s:.1f} s")
        if self.rate():
            # the work's own pace, and the whole command's, so neither reads as the other
            after = " after it" if self.compile_s >= 0.05 else ""
            overall = self.done / self.elapsed() if self.elapsed() > 0 else 0.0
            pace = f"{_number(self.rate())}/s{after}"
            notes.append(f"{pace}, {_number(overall)}/s overall" if after else pace)
        if notes:
            line += f" ({'; '.join(notes)})"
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


def compute_and_write(command: str, unit: str, *, live: bool, compute, write,
                      writing: str = "writing"):  # fmt: skip
    """The block every analysis command runs: ``compute(bar)`` under the progress line of
    ``command`` (``done/total`` counted in ``unit``; ``live=False`` for ``--no-progress``), then
    ``write(result)`` in the phase named ``writing``; the final line is printed before the
    command's answer. Returns ``(result, what write returned)``."""
    with Progress(command, unit=unit, live=live) as bar:
        result = compute(bar)
        bar.phase(writing)
        return result, write(result)


def _line_column(owner: Progress):
    """The whole line as one rich column (rich loads only when a live line is drawn)."""
    from rich.progress import ProgressColumn
    from rich.text import Text

    class LineColumn(ProgressColumn):
        """The whole line as one column: rich draws and redraws it, :meth:`Progress.line`
        says what it holds."""

        def __init__(self, owner: Progress):
            super().__init__()
            self.owner = owner

        def render(self, task) -> Text:
            width = self.owner._live.console.width if self.owner._live else WIDTH
            return Text(self.owner.line(width), no_wrap=True, overflow="crop")

    return LineColumn(owner)


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _number(value: float) -> str:
    """Three significant digits, without an exponent (``0.25``, ``41.2``, ``4490``)."""
    return f"{value:.3g}" if value < 1e3 else f"{value:.0f}"


def _clock(seconds: float, *, always_minutes: bool = False) -> str:
    """``4.2 s`` under a minute (an ETA of a short command needs its tenths), else
    ``m:ss`` or ``h:mm:ss``; the elapsed field is always ``m:ss``."""
    if seconds < 60 and not always_minutes:
        return f"{seconds:.1f} s"
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    if hours:
        return f"{hours}:{rest // 60:02d}:{rest % 60:02d}"
    return f"{rest // 60}:{rest % 60:02d}"
