"""The ``uwb`` command: a click group whose subcommands are imported only when run (``uwb --help`` stays fast).

Exit codes: 0 success, 1 an expected failure (one line on stderr, no traceback), 2 a usage error,
3 a ``--fail-above`` gate tripped (``uwb bench``), 130 interrupted.
"""

from __future__ import annotations

import importlib
import os
import sys

import click

from uwbcli import __version__
from uwbcli.errors import UwbError

# name -> (module under uwbcli.cli, one-line description). Order is the pipeline's.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "record": ("record", "Record a board over a serial port (or a capture file) to an MCAP range log."),
    "calibrate": ("calibrate", "Fit each channel's scale-factor error and bias at surveyed points (Eq. 3-4)."),
    "localize": ("localize", "Estimate positions from a range log with one of the methods (CSV or MCAP)."),
    "bench": ("bench", "Run every method on a log: accuracy against truth, time per epoch, plots."),
    "simulate": ("simulate", "Write a simulated site, range log and truth (the paper's scenario by default)."),
    "survey": ("survey", "Estimate anchor positions from anchor-anchor ranges and walks -> a site file."),
    "plan": ("plan", "Map the position Cramer-Rao bound over a room for a site's anchors; what-if, suggestions."),
    "convert": ("convert", "Convert a range log between CSV and MCAP, losslessly."),
    "info": ("info", "Summarise a range log: tags, anchors, epochs, rate, gaps, device counters."),
    "methods": ("methods", "List the localization methods with their tuning and defaults."),
}

EPILOG = """\b
A whole pipeline:
  uwb simulate --out-dir demo
  uwb localize demo/walk.mcap --site demo/site.json --algo ckf-c -o track.csv
  uwb bench demo/walk.mcap --site demo/site.json --truth demo/truth.csv
\b
Live, behind a board:
  uwb record --port /dev/ttyACM0 -o - | uwb localize - --site site.json --algo ekf-c

Data goes to stdout, progress and logs to stderr; '-' means stdin or stdout.
Exit codes: 0 ok, 1 bad input or failure, 2 usage error, 3 a --fail-above gate tripped.
"""


class LazyGroup(click.Group):
    """Lists subcommands from :data:`SUBCOMMANDS` and imports a subcommand's module only to run it."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(SUBCOMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        entry = SUBCOMMANDS.get(cmd_name)
        if entry is None:
            return None
        module = importlib.import_module(f"uwbcli.cli.{entry[0]}")
        return module.command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, help_text) for name, (_, help_text) in SUBCOMMANDS.items()]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, epilog=EPILOG, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "-V", "--version", prog_name="uwb", message="%(prog)s %(version)s")
def cli() -> None:
    """uwb: IR-UWB indoor localization from two-way-ranging logs (EVK1000/TREK1000, DWM1001).

    Record ranges, calibrate each tag-anchor channel, localize with the methods compared by Cho et al.
    (2017) and better ones, and benchmark them against truth.
    """


def main(argv: list[str] | None = None) -> None:
    """Entry point: one line and exit 1 for expected failures; quiet exit on a broken pipe."""
    try:
        rc = cli.main(args=argv, prog_name="uwb", standalone_mode=False)
    except UwbError as err:
        click.echo(f"uwb: error: {err}", err=True)
        sys.exit(1)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Abort:
        click.echo("uwb: interrupted", err=True)
        sys.exit(130)
    except KeyboardInterrupt:
        click.echo("uwb: interrupted", err=True)
        sys.exit(130)
    except BrokenPipeError:
        _quiet_broken_pipe()
    except OSError as err:
        if err.errno == 32:  # EPIPE surfacing through a wrapper
            _quiet_broken_pipe()
        raise
    sys.exit(rc if isinstance(rc, int) else 0)


def _quiet_broken_pipe() -> None:
    """Downstream closed (``uwb ... | head``): stop quietly, as Unix tools do."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except OSError:
        pass
    sys.exit(0)


if __name__ == "__main__":
    main()
