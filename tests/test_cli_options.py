"""The CLI's option sets only grow: every option and argument each command (and subcommand)
had when ``tests/data/cli_options.json`` was written must still exist on the same command.

The snapshot was taken from the code before the structure clean-up of issue 31; new options
are allowed, a lost one fails. To record an option removed on purpose, regenerate it with
``python tests/test_cli_options.py`` and say why in the commit.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

SNAPSHOT = Path(__file__).parent / "data" / "cli_options.json"


def _parameter_names(param) -> list[str]:
    """An option's every spelling (``--out``, ``-o``, ``--no-x``), an argument's name.

    Duck-typed: typer (0.28) builds its commands with a click of its own (``typer._click``),
    so ``isinstance`` against the ``click`` package would miss every option."""
    if param.param_type_name == "option":
        return [*param.opts, *param.secondary_opts]
    return [f"<{param.name}>"]


def option_tree() -> dict[str, list[str]]:
    """For each command path (``jaxvib``, ``jaxvib run``, ``jaxvib cache clear``, ...) the
    sorted list of its parameters' option strings and argument names."""
    import typer.main

    from jaxvib.cli import app

    tree: dict[str, list[str]] = {}

    def walk(command, path: str) -> None:
        tree[path] = sorted(name for p in command.params for name in _parameter_names(p))
        for name, sub in getattr(command, "commands", {}).items():  # a group's subcommands
            walk(sub, f"{path} {name}")

    walk(typer.main.get_command(app), "jaxvib")
    return tree


def test_no_command_lost_an_option():
    snapshot = json.loads(SNAPSHOT.read_text())
    current = option_tree()
    lost = {
        path: sorted(set(names) - set(current.get(path, ()))) for path, names in snapshot.items()
    }
    lost = {path: names for path, names in lost.items() if names or path not in current}
    assert not lost, f"commands that lost options or were removed (path: lost): {lost}"


def test_snapshot_is_not_empty():
    """The comparison above passes vacuously on an empty snapshot: it must name the commands."""
    snapshot = json.loads(SNAPSHOT.read_text())
    assert {"jaxvib", "jaxvib run", "jaxvib analyse"} <= set(snapshot)
    assert "--json" in snapshot["jaxvib run"]


if __name__ == "__main__":  # regenerate the snapshot (only for an option removed on purpose)
    SNAPSHOT.write_text(json.dumps(option_tree(), indent=1, sort_keys=True) + "\n")
    sys.stdout.write(f"wrote {SNAPSHOT}\n")
