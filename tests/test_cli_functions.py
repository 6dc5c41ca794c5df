"""Every command is a module-level function with plain Python defaults: it can be read, called
and tested as a function, and a call prints what the command line prints."""

from __future__ import annotations

import inspect
import json
import sys

import pytest
import typer
from synthetic_run import write_fake_run
from typer.testing import CliRunner

from jaxvib.cli import app
from jaxvib.cli.cache import cache_info
from jaxvib.cli.common import UsageError
from jaxvib.cli.modes import params
from jaxvib.cli.run import summary
from jaxvib.study import default_study

runner = CliRunner()


def _commands(typer_app: typer.Typer):
    yield from typer_app.registered_commands
    for group in typer_app.registered_groups:
        yield from _commands(group.typer_instance)


def test_every_command_is_a_module_level_function_with_plain_defaults():
    commands = list(_commands(app))
    assert len(commands) >= 18
    for info in commands:
        function = inspect.unwrap(info.callback)  # the error and configure wrappers
        module = sys.modules[function.__module__]
        assert function.__module__.startswith("jaxvib.cli.")
        assert getattr(module, function.__name__) is function, function.__qualname__
        for name, p in inspect.signature(function).parameters.items():
            assert not isinstance(p.default, typer.models.ParameterInfo), (function, name)


def test_params_called_as_a_function_prints_what_the_command_prints(capsys):
    params(model="halfcar", set_=["k_f=5e4"], json_=True)
    called = json.loads(capsys.readouterr().out)
    result = runner.invoke(app, ["params", "--model", "halfcar", "--set", "k_f=5e4", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout) == called
    assert called["k_f"]["value"] == 5e4 and called["k_f"]["overridden"] is True


def test_summary_called_as_a_function(tmp_path, capsys):
    study = default_study().replace(n_samples=200, chunk_size=100)
    run = write_fake_run(study, tmp_path / "run")
    summary(run, below=1.5, as_json=True)
    obj = json.loads(capsys.readouterr().out)
    assert obj["n"] == 200 and obj["below"]["x_hz"] == 1.5
    summary(run)  # the text summary, as `jaxvib summary RUN` prints it
    assert capsys.readouterr().out == runner.invoke(app, ["summary", str(run)]).stdout


def test_cache_info_called_as_a_function(capsys):
    cache_info(json_=True)
    obj = json.loads(capsys.readouterr().out)
    assert set(obj) == {"root", "disabled", "caches"}


def test_a_function_call_raises_what_the_command_line_prints_as_one_line(tmp_path):
    with pytest.raises(ValueError, match="unknown parameter 'K_SFF'"):
        params(set_=["K_SFF=3"])
    with pytest.raises(UsageError, match="--hist"):
        summary(tmp_path, hist=tmp_path / "h.txt")
