"""``jaxvib cache info`` and ``jaxvib cache clear``: the persistent compilation cache."""

from __future__ import annotations

import typer

from jaxvib.cli.common import JSON_OPTION, cli_errors, echo_json


def _size(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 2**10:.1f} KiB"


def register(app: typer.Typer) -> None:
    group = typer.Typer(
        help="The persistent compilation cache (compiled once per machine and JAX version).",
        no_args_is_help=True,
    )
    app.add_typer(group, name="cache")

    @group.command()
    @cli_errors
    def info(json_: bool = JSON_OPTION) -> None:
        """Where the cache lives, how many entries it holds and how big it is."""
        from jaxvib.jaxsetup import ENV_NO_CACHE, cache_disabled, cache_listing, cache_root

        rows, off = cache_listing(), cache_disabled()
        if json_:
            echo_json({"root": str(cache_root()), "disabled": off, "caches": rows})
            return
        note = f" ({ENV_NO_CACHE}=1: off)" if off else ""
        typer.echo(f"compile cache root: {cache_root()}{note}")
        for row in rows:
            what = "this jax and CPU" if row["current"] else "other jax or CPU"
            state = f"{row['entries']} entries, {_size(row['bytes'])}" if row["exists"] else "empty"
            typer.echo(f"  {row['path']}  ({what}): {state}")

    @group.command()
    @cli_errors
    def clear(json_: bool = JSON_OPTION) -> None:
        """Delete every jaxvib compile cache (the next run compiles again)."""
        from jaxvib.jaxsetup import clear_caches

        removed = clear_caches()
        if json_:
            echo_json({"removed": removed})
            return
        freed = sum(row["bytes"] for row in removed)
        typer.echo(f"removed {len(removed)} cache folder(s), {_size(freed)}")
