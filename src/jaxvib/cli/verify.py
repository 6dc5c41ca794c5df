"""``jaxvib verify``: recompute rows of every part of a run and compare them bit for bit."""

from typing import Annotated

import typer

from jaxvib.cli.common import (
    WAIT_TIMEOUT_S,
    JsonFlag,
    RunDir,
    UsageError,
    WaitTimeout,
    check_wait_timeout,
    echo_json,
    echo_warnings,
)


def _fraction(fraction: float | None, every: bool) -> float:
    """The share of each part's rows to recompute: --all is 1; --fraction in (0, 1]."""
    from jaxvib.driver.verify import DEFAULT_FRACTION

    if every and fraction is not None:
        raise UsageError("give --fraction F or --all, not both")
    if every:
        return 1.0
    if fraction is None:
        return DEFAULT_FRACTION
    if not 0.0 < fraction <= 1.0:  # NaN fails too
        raise UsageError(f"--fraction must be in (0, 1]; got {fraction}")
    return float(fraction)


def verify(
    directory: RunDir,
    fraction: Annotated[
        float | None,
        typer.Option(
            "--fraction",
            "-f",
            help="Share of each part's rows to recompute (at least 4 rows a part; default 0.01).",
        ),
    ] = None,
    every: Annotated[bool, typer.Option("--all", help="Recompute every row.")] = False,
    seed: Annotated[int, typer.Option("--seed", help="Picks the rows recomputed.")] = 0,
    wait: Annotated[
        bool, typer.Option("--wait", help="Wait for a run on DIRECTORY to end instead of refusing.")
    ] = False,
    wait_timeout: WaitTimeout = WAIT_TIMEOUT_S,
    as_json: JsonFlag = False,
) -> None:
    """Recompute rows of every part and compare them bit for bit with the stored rows.

    A part whose rows match is verified (also one kept unverified after its manifest was
    lost); one that differs is named and set aside (_jaxvib/bad/) for a run to recompute.
    Exit code 1 if any part was set aside or could not be compared."""
    share = _fraction(fraction, every)
    check_wait_timeout(wait_timeout)
    if not directory.is_dir():
        raise UsageError(f"{directory}: no such results directory")
    from jaxvib.driver.verify import verify_run
    from jaxvib.jaxsetup import load_lapack_pointers

    load_lapack_pointers()
    result = verify_run(directory, fraction=share, seed=seed, wait=wait, wait_timeout=wait_timeout)
    echo_warnings(result.problems)
    if as_json:
        echo_json(result.to_dict())
    else:
        typer.echo(_text(result))
    if not result.ok:
        raise typer.Exit(code=1)


def _text(result) -> str:
    checked = sum(p.checked for p in result.parts)
    rows = sum(p.rows for p in result.parts)
    lines = [f"verified {result.out_dir}: {checked} of {rows} rows recomputed in "
             f"{len(result.parts)} part(s), compared bit for bit"]  # fmt: skip
    for part in result.parts:
        if part.verdict != "match":
            lines.append(f"  chunk {part.chunk}: {part.verdict}: {part.detail}")
    matched = sum(p.verdict == "match" for p in result.parts)
    lines.append(f"{matched} part(s) match, {len(result.problems)} set aside")
    if result.unverified:
        lines.append(f"still unverified: chunks {list(result.unverified)}")
    if not result.written:
        lines.append("the directory cannot be written: nothing was recorded or set aside")
    return "\n".join(lines)


def register(app: typer.Typer) -> None:
    from jaxvib.cli.common import cli_errors

    app.command()(cli_errors(verify))
