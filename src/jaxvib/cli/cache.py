"""``jaxvib cache info`` and ``jaxvib cache clear``: the persistent compilation cache."""

import typer

from jaxvib.cli.common import JsonFlag, cli_errors, echo_json
from jaxvib.jaxsetup import ENV_NO_CACHE, cache_disabled, cache_listing, cache_root, clear_caches


def _size(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 2**10:.1f} KiB"


def cache_info(json_: JsonFlag = False) -> None:
    """Where the cache lives, how many entries it holds and how big it is."""
    rows, off = cache_listing(), cache_disabled()
    if json_:
        echo_json({"root": str(cache_root()), "disabled": off, "caches": rows})
        return
    note = f" ({ENV_NO_CACHE}=1: off)" if off else ""
    typer.echo(f"compile cache root: {cache_root()}{note}")
    for row in rows:
        what = "this jax and CPU" if row["current"] else "other jax or CPU"
        state = (
            f"{row['entries']} entries, {row['programs']} traced programs, {_size(row['bytes'])}"
            if row["exists"]
            else "empty"
        )
        typer.echo(f"  {row['path']}  ({what}): {state}")


def cache_clear(json_: JsonFlag = False) -> None:
    """Delete every jaxvib compile cache (the next run compiles again)."""
    removed = clear_caches()
    if json_:
        echo_json({"removed": removed})
        return
    freed = sum(row["bytes"] for row in removed)
    typer.echo(f"removed {len(removed)} cache folder(s), {_size(freed)}")


def register(app: typer.Typer) -> None:
    group = typer.Typer(
        help="The persistent compilation cache (compiled once per machine and JAX version).",
        no_args_is_help=True,
    )
    group.command("info")(cli_errors(cache_info))
    group.command("clear")(cli_errors(cache_clear))
    app.add_typer(group, name="cache")
