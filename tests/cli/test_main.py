"""The `uwb` command itself: help, version, usage errors, import cost."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import pytest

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
            "heavy = [m for m in ('numpy', 'scipy', 'pandas', 'matplotlib', 'mcap', 'serial', 'rich', 'shutil')\n"
            "         if m in sys.modules]\n"
            "print('HEAVY:' + ','.join(heavy))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip().splitlines()[-1] == "HEAVY:"


def test_every_subcommand_has_help():
    for name in COMMANDS:
        result = run_uwb(name, "--help")
        assert result.returncode == 0, (name, result.stderr)
        assert b"Usage: uwb " + name.encode() in result.stdout


def _entry(body: str, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """`uwb ARGS` run as this Python's main module would run it (so ``__main__.main`` is uwb's), after ``body``."""
    code = f"import sys\nfrom uwbcli.cli.main import main\n{body}\nsys.argv = ['uwb', *sys.argv[1:]]\nmain()\n"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, env=env)


def test_the_quick_exit_keeps_every_row_and_the_exit_code(tmp_path):
    """Without the interpreter's shutdown (nothing registered to run at exit) stdout is still complete, and an
    error keeps its exit code; the same run writing a file gives the same bytes."""
    from tests.conftest import SAMPLES

    log, site = SAMPLES / "sim" / "walk.csv", SAMPLES / "sim" / "site.json"
    piped = _entry("", "localize", str(log), "--site", str(site), "--algo", "ekf-c", "-o", "-")
    assert piped.returncode == 0, piped.stderr
    written = run_uwb("localize", log, "--site", site, "--algo", "ekf-c", "-o", tmp_path / "t.csv")
    assert written.returncode == 0 and piped.stdout == (tmp_path / "t.csv").read_bytes()
    assert len(piped.stdout.splitlines()) > 100
    bad = _entry("", "localize", str(tmp_path / "missing.csv"), "--site", str(site), "--algo", "ils")
    assert bad.returncode == 1 and bad.stderr.startswith(b"uwb: error: ")


def test_exit_handlers_still_run():
    """An atexit function (a coverage hook, a pool's cleanup) or development mode: the normal shutdown (which
    also finalises objects: the quick exit does not)."""
    finalised = "class Last:\n    def __del__(self):\n        print('finalised', file=sys.stderr)\nlast = Last()"
    quick = _entry(finalised, "--version")
    assert quick.returncode == 0 and quick.stdout.startswith(b"uwb 0.") and b"finalised" not in quick.stderr
    hook = "import atexit\natexit.register(lambda: print('atexit ran', file=sys.stderr))"
    result = _entry(f"{finalised}\n{hook}", "--version")
    assert result.returncode == 0 and result.stdout.startswith(b"uwb 0.")
    assert b"atexit ran" in result.stderr and b"finalised" in result.stderr
    result = _entry(finalised, "--version", env={**os.environ, "PYTHONDEVMODE": "1"})
    assert result.returncode == 0 and result.stdout.startswith(b"uwb 0.") and b"finalised" in result.stderr


@pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba is not installed")
def test_a_compiled_run_runs_the_exit_functions_and_skips_the_rest_of_the_shutdown(tmp_path):
    """With numba loaded (its five atexit functions registered) the exit functions run and the rest of the
    shutdown (its 0.3-0.4 s of CPU) is skipped; the track is the same bytes as a plain run's."""
    from tests.conftest import SAMPLES

    log, site = SAMPLES / "sim" / "walk.csv", SAMPLES / "sim" / "site.json"
    finalised = "class Last:\n    def __del__(self):\n        print('finalised', file=sys.stderr)\nlast = Last()"
    hook = "import atexit\natexit.register(lambda: print('atexit ran', file=sys.stderr))"
    args = ("localize", str(log), "--site", str(site), "--algo", "ekf-c", "-o", "-")
    env = {k: v for k, v in os.environ.items() if k != "UWB_NO_JIT"}
    compiled = _entry(f"{finalised}\n{hook}", *args, env={**env, "UWB_JIT_MIN_EPOCHS": "0", "UWB_NO_AOT": "1"})
    assert compiled.returncode == 0, compiled.stderr
    assert b"atexit ran" in compiled.stderr and b"finalised" not in compiled.stderr
    plain = _entry(f"{finalised}\n{hook}", *args, env={**env, "UWB_JIT_MIN_EPOCHS": "1000000000"})
    assert plain.returncode == 0 and b"finalised" in plain.stderr  # no numba: the normal shutdown, as before
    assert compiled.stdout == plain.stdout and len(plain.stdout.splitlines()) > 100


def test_a_csv_run_loads_neither_the_mcap_nor_the_ros_nor_the_live_code(tmp_path):
    """A CSV log to a CSV track: the readers and writers of the other formats, the bags' reader, the live view,
    hashlib (the metadata record's file hashes: a CSV track has none), the many-logs job, the calibration
    reader and table (no --calibration), tempfile (the atomic output makes its own name) and glob stay unloaded;
    so does dataclasses (its classes are model/record.py's records: a dataclass costs 2-4 M instructions to
    create)."""
    from tests.conftest import SAMPLES

    code = ("import sys; from uwbcli.cli.main import cli\n"
            f"cli.main(['localize', {str(SAMPLES / 'sim' / 'walk.csv')!r}, '--site', "
            f"{str(SAMPLES / 'sim' / 'site.json')!r}, '--algo', 'ekf-c', '-o', {str(tmp_path / 't.csv')!r}], "
            "standalone_mode=False)\n"
            "unneeded = ('uwbcli.io.mcap_io', 'uwbcli.io.foxglove', 'uwbcli.io.live', 'uwbcli.io.rosbag_read', "
            "'uwbcli.io.mcap_read', 'uwbcli.io.mcap_chunks', 'uwbcli.localize.files', 'uwbcli.io.calibration_file', "
            "'uwbcli.model.calibration', 'tempfile', 'shutil', 'glob', 'hashlib', 'pandas', 'scipy', 'mcap', 'rich', "
            "'numba', 'dataclasses')\n"
            "print('LOADED:' + ','.join(m for m in unneeded if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "LOADED:"
    assert len((tmp_path / "t.csv").read_text().splitlines()) > 100


def test_the_ros_option_defaults_are_the_readers():
    """--ros-* at their defaults put nothing in effect: they must be the reader's own defaults."""
    from uwbcli.cli.ros_options import DEFAULTS
    from uwbcli.io.rosbag_read import RosReadOptions

    defaults = RosReadOptions()
    assert DEFAULTS == (defaults.tag, defaults.time, defaults.window_s) and defaults.topics == {}
