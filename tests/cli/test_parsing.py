"""The subcommands' parser (cli/parsing.py) parses every command line as click's own does, errors included, and
a short option no longer costs the difflib import of the exception click builds and drops."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Any

import click
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import run_uwb, uwb_executable
from uwbcli.cli.main import SUBCOMMANDS
from uwbcli.cli.parsing import Command, ShortOptionsFirstParser, _ClickParser

COMMANDS = {name: importlib.import_module(f"uwbcli.cli.{module}").command for name, (module, _) in SUBCOMMANDS.items()}


def _context(command: click.Command) -> click.Context:
    return click.Context(command, info_name=command.name, help_option_names=["-h", "--help"])  # as `uwb`'s group


def _parse(parser_class: type, command: click.Command, args: list[str]) -> Any:
    ctx = _context(command)
    parser = parser_class(ctx)
    for param in command.get_params(ctx):
        param.add_to_parser(parser, ctx)
    try:
        opts, largs, order = parser.parse_args(args=list(args))
    except click.ClickException as err:
        return type(err).__name__, err.format_message()
    return opts, largs, [p.name for p in order]


def _tokens(command: click.Command) -> st.SearchStrategy[str]:
    names = [n for p in command.get_params(_context(command)) if isinstance(p, click.Option)
             for n in p.opts + p.secondary_opts]
    shorts = [n for n in names if not n.startswith("--")]
    attached = st.builds(lambda n, v: n + v, st.sampled_from(shorts or ["-x"]), st.sampled_from(["1", "x", "=2", ""]))
    with_equals = st.builds(lambda n, v: f"{n}={v}", st.sampled_from(names), st.sampled_from(["1", "a", ""]))
    combined = st.builds(lambda a, b: a + b[1:], st.sampled_from(shorts or ["-x"]), st.sampled_from(shorts or ["-y"]))
    return st.one_of(st.sampled_from(names), attached, with_equals, combined,
                     st.sampled_from(["-", "--", "-Z", "--nope", "-oo", "walk.csv", "0.5", "ekf-c", "-1", "-0.5"]))


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_uses_the_parser(name: str) -> None:
    command = COMMANDS[name]
    assert isinstance(command, Command)
    assert type(command.make_parser(_context(command))) is ShortOptionsFirstParser


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(COMMANDS)), st.data())
def test_parses_as_click_does(name: str, data: st.DataObject) -> None:
    command = COMMANDS[name]
    args = data.draw(st.lists(_tokens(command), max_size=8))
    assert _parse(ShortOptionsFirstParser, command, args) == _parse(_ClickParser, command, args)


def test_a_short_option_imports_no_difflib(tmp_path: Path) -> None:
    """`uwb localize ... -o track.csv` (the start-up benchmark's run) no longer loads difflib (about 6 ms there)."""
    assert run_uwb("simulate", "-d", tmp_path, "--duration", "1", "--log-format", "csv").returncode == 0
    import subprocess

    run = subprocess.run([sys.executable, "-X", "importtime", uwb_executable(), "localize", str(tmp_path / "walk.csv"),
                          "--site", str(tmp_path / "site.json"), "-o", str(tmp_path / "track.csv"), "--algo", "ekf-c"],
                         capture_output=True, text=True, check=True)
    imported = {line.rsplit("|", 1)[-1].strip() for line in run.stderr.splitlines() if line.startswith("import time:")}
    assert "click" in imported
    assert "difflib" not in imported
    assert (tmp_path / "track.csv").stat().st_size > 0


def test_unknown_short_option_still_suggests(tmp_path: Path) -> None:
    run = run_uwb("localize", "walk.csv", "-Q")
    assert run.returncode == 2
    assert b"No such option '-Q'." in run.stderr
    run = run_uwb("localize", "walk.csv", "--algoo", "ils")
    assert run.returncode == 2
    assert b"No such option '--algoo'. Did you mean '--algo'?" in run.stderr
