"""The `uwb` command itself: help, version, usage errors, import cost."""

from __future__ import annotations

import subprocess
import sys

from tests.conftest import run_uwb

COMMANDS = ["record", "calibrate", "localize", "bench", "simulate", "convert", "info", "methods"]


def test_help_lists_every_subcommand_with_a_pipeline_example():
    for flag in ("--help", "-h"):
        result = run_uwb(flag)
        assert result.returncode == 0
        out = result.stdout.decode()
        for name in COMMANDS:
            assert f"  {name} " in out
        assert "uwb record --port /dev/ttyACM0 -o - | uwb localize -" in out


def test_version():
    result = run_uwb("--version")
    assert result.returncode == 0 and result.stdout.decode().startswith("uwb 0.")


def test_usage_errors_exit_2():
    assert run_uwb("no-such-command").returncode == 2
    assert run_uwb("simulate", "--rate", "fast").returncode == 2
    assert run_uwb("convert").returncode == 2


def test_help_does_not_import_the_heavy_modules():
    code = ("import sys; from uwbcli.cli.main import cli\n"
            "try:\n    cli.main(['--help'], standalone_mode=False)\nexcept SystemExit:\n    pass\n"
            "heavy = [m for m in ('numpy', 'scipy', 'pandas', 'matplotlib', 'mcap', 'serial', 'rich')\n"
            "         if m in sys.modules]\n"
            "print('HEAVY:' + ','.join(heavy))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip().splitlines()[-1] == "HEAVY:"


def test_every_subcommand_has_help():
    for name in COMMANDS:
        result = run_uwb(name, "--help")
        assert result.returncode == 0, (name, result.stderr)
        assert b"Usage: uwb " + name.encode() in result.stdout
