"""Every `dlo` subcommand (and sub-subcommand) answers --help with a usage text."""

from __future__ import annotations

import click
import pytest
from click.testing import CliRunner

from services.cli import COMMANDS, main


def _all_paths():
    ctx = click.Context(main)
    for name in main.list_commands(ctx):
        cmd = main.get_command(ctx, name)
        yield (name,)
        if isinstance(cmd, click.Group):
            for sub in cmd.list_commands(ctx):
                yield (name, sub)


@pytest.mark.parametrize("path", list(_all_paths()), ids=" ".join)
def test_help_teaches(path):
    result = CliRunner().invoke(main, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert result.output.startswith("Usage: ")
    body = result.output.split("\n", 2)[2]
    assert len(body.strip()) > 20, f"`dlo {' '.join(path)} --help` says too little"


def test_table_names_only_real_commands():
    ctx = click.Context(main)
    for name in main.list_commands(ctx):
        assert isinstance(main.get_command(ctx, name), click.Command), COMMANDS[name]


def test_unknown_command_fails():
    result = CliRunner().invoke(main, ["no-such-command"])
    assert result.exit_code != 0
