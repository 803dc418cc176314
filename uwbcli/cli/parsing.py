"""The subcommands' option parser: click's, without the exception it builds and drops for every short option.

click matches an argument such as ``-o`` first as a long option; when that fails it constructs a
``NoSuchOption`` (which imports difflib and ranks every long option as a close match for its message: about
6 ms, the first time in a process, of a 10-epoch `uwb localize`), catches it and matches the short option.
:class:`Command`'s parser goes to the short-option match directly where the long match cannot succeed: the
same parse, the same errors (tests/cli/test_parsing.py compares the two on generated command lines).
"""

from __future__ import annotations

from typing import Any

import click
from click import parser as click_parser

# click >= 8.2 names its parser _OptionParser (the public OptionParser is a deprecated alias there)
_ClickParser: Any = getattr(click_parser, "_OptionParser", None) or click_parser.OptionParser


class ShortOptionsFirstParser(_ClickParser):
    """click's parser; a one-dash argument that names no long option goes straight to the short options."""

    def _process_opts(self, arg: str, state: Any) -> None:
        name = arg.split("=", 1)[0]
        normalize = self.ctx is not None and self.ctx.token_normalize_func is not None
        if arg[:2] not in self._opt_prefixes and not normalize and name not in self._long_opt:
            self._match_short_opt(arg, state)  # where click goes once its long match has raised NoSuchOption
            return
        super()._process_opts(arg, state)


class Command(click.Command):
    """A subcommand whose options are parsed by :class:`ShortOptionsFirstParser`."""

    def make_parser(self, ctx: click.Context) -> Any:
        parser = ShortOptionsFirstParser(ctx)
        for param in self.get_params(ctx):
            param.add_to_parser(parser, ctx)
        return parser
