"""Shared test helpers: run the installed `uwb` entry point as a real process."""

from __future__ import annotations

import compileall
import functools
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# Property tests are part of the deterministic suite: the same examples on every run and machine ("uwb", the
# default). "fuzz" is the long, random run for hunting (docs/reliability.md):
#   HYPOTHESIS_PROFILE=fuzz python -m pytest -k "fuzz or property or given"    (or --hypothesis-profile=fuzz)
#   UWB_FUZZ_EXAMPLES=N sets the fuzz profile's examples per test (default 20,000)
settings.register_profile("uwb", derandomize=True, print_blob=True)
settings.register_profile("fuzz", max_examples=int(os.environ.get("UWB_FUZZ_EXAMPLES", "20000")), derandomize=False,
                          deadline=None, print_blob=True)
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "uwb")
settings.load_profile(PROFILE)


def examples(n: int, **options) -> settings:
    """A test's hypothesis settings: ``n`` examples in the deterministic suite, the fuzz profile's count (and
    random draws) under ``HYPOTHESIS_PROFILE=fuzz`` (an explicit ``max_examples`` would override a profile)."""
    count = settings.get_profile("fuzz").max_examples if PROFILE == "fuzz" else n
    return settings(max_examples=count, deadline=None, **options)

REPO = Path(__file__).resolve().parent.parent
SAMPLES = REPO / "samples"
# real recorded data (LIAS-CUHKSZ, MIT): the copy shipped in samples/, else the shared datasets folder
DATASETS = REPO.parent / "shared" / "datasets"


def pytest_sessionstart(session: pytest.Session) -> None:
    """Byte-compile uwbcli once, into its own __pycache__ (git-ignored), before any test starts a `uwb` process.

    With PYTHONDONTWRITEBYTECODE=1 in the environment (as in some shells and CI) nothing writes bytecode, so every
    `uwb` subprocess would compile its ~60 modules from source again (~0.1 s CPU each). Subprocesses still *read*
    bytecode, and the importer checks each .pyc against its source, so a stale one is never used. Files already
    up to date are skipped (a second session costs a stat per file); a read-only tree just keeps compiling."""
    compileall.compile_dir(REPO / "uwbcli", quiet=2)


MAX_WORKERS = 4  # pytest-xdist's `-n auto` (pyproject.toml): a worker a CPU, at most this many


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int | None:
    """`-n auto`: one worker per CPU this process may use, at most MAX_WORKERS (the CLI tests run `uwb` as
    processes of their own; more workers than that cost memory, not time). PYTEST_XDIST_AUTO_NUM_WORKERS, when
    set, is xdist's own choice (None defers to it); `-n 0` runs the tests in this one process."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(MAX_WORKERS, cpus))


@pytest.fixture(autouse=True)
def _cli_settings_restored():
    """The running command's settings, which a CLI command run in this process sets (the golden cases'
    CliRunner): recording_guard's ``--force`` and the provenance of what it writes. Restored after every test, so
    no test depends on which tests ran before it in its worker (pytest-xdist deals a worker any files)."""
    from uwbcli.io import provenance, recording_guard

    force, switch, run = recording_guard._force, recording_guard._switch, dict(provenance._run)
    yield
    recording_guard._force, recording_guard._switch = force, switch
    provenance._run.clear()
    provenance._run.update(run)


@functools.cache
def build_kernels_first() -> None:
    """Build the compiled (AOT) kernel module for the current sources, once a test process, before its first `uwb`
    process (uwb_executable), with no timeout: ``python -m uwbcli.algorithms.aot``, a no-op when it is built.

    Without it the first `uwb bench` after an edit of uwbcli/algorithms (bench compiles whatever the log's length:
    numba's JIT, 43 s of CPU with its cache cold) or the first run of 4096 epochs (which builds the module, 1.5-3
    min of CPU) paid that inside its test's timeout (run_uwb: 120 s): on the shared 2-core machine under load
    two `-n 2` workers' first bench tests (test_filters_test_calibrated_ranges_at_the_calibrated_sigma,
    test_three_anchors_a_restart_does_not_take_the_mirror_fix) timed out once and passed on a rerun. A build
    that fails is left to the runs (jit.build_kernels: one line, then the JIT)."""
    from uwbcli.algorithms import jit
    from uwbcli.algorithms.exports import failed_note_path, kernels_path

    if jit.ENABLED and jit.AOT and not kernels_path().is_file() and not failed_note_path().is_file():
        subprocess.run([sys.executable, "-m", "uwbcli.algorithms.aot"], cwd=REPO, stdin=subprocess.DEVNULL,
                       capture_output=True, check=False)


def uwb_executable() -> str:
    """The installed console script (next to this Python first, so a venv's `uwb` wins); the compiled kernels
    are built first (:func:`build_kernels_first`)."""
    build_kernels_first()
    beside = Path(sys.executable).with_name("uwb")
    if beside.exists():
        return str(beside)
    found = shutil.which("uwb")
    if found is None:
        pytest.fail("the `uwb` entry point is not installed (pip install -e '.[test]')")
    return found


def run_uwb(*args: str, input: bytes | None = None, cwd: Path | None = None, timeout: float = 120,
            env: dict | None = None) -> subprocess.CompletedProcess:
    """Run `uwb ARGS` and capture stdout/stderr as bytes (``COLUMNS`` not passed on: a table in a pipe is one line
    a row whatever the environment, or a test in the same worker, set; ``env`` may set it)."""
    full_env = dict(os.environ)
    full_env.pop("PYTHONUNBUFFERED", None)
    full_env.pop("COLUMNS", None)
    if env:
        full_env.update(env)
    return subprocess.run([uwb_executable(), *map(str, args)], input=input, capture_output=True, cwd=cwd,
                          timeout=timeout, env=full_env)


@pytest.fixture
def uwb():
    """`uwb(*args, input=b"...")` -> CompletedProcess (stdout/stderr bytes)."""
    return run_uwb


def run_uwb_tty(*args: str, stdout_tty: bool = True, stderr_tty: bool = False, columns: int = 80,
                cwd: Path | None = None, timeout: float = 120, env: dict | None = None) -> tuple[int, bytes, bytes]:
    """Run `uwb ARGS` with stdout and/or stderr on a pseudo-terminal ``columns`` wide (the other stream a pipe).

    Returns (exit code, what the terminal showed, what the pipe got); the terminal's bytes come from the pty's
    master side, so they are what a user would see (with the terminal's CR LF line ends)."""
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))
    full_env = dict(os.environ)
    full_env.pop("PYTHONUNBUFFERED", None)
    full_env.pop("COLUMNS", None)
    full_env["TERM"] = "xterm"
    if env:
        full_env.update(env)
    proc = subprocess.Popen([uwb_executable(), *map(str, args)], stdin=subprocess.DEVNULL,
                            stdout=slave if stdout_tty else subprocess.PIPE,
                            stderr=slave if stderr_tty else subprocess.PIPE, cwd=cwd, env=full_env)
    os.close(slave)
    seen = bytearray()
    piped = proc.stderr if stdout_tty else proc.stdout
    assert piped is not None
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(master, selectors.EVENT_READ)
    sel.register(piped, selectors.EVENT_READ)
    got = bytearray()
    open_ends = 2
    import time

    deadline = time.monotonic() + timeout
    while open_ends and time.monotonic() < deadline:
        for key, _ in sel.select(timeout=1.0):
            try:
                data = os.read(key.fd, 65536)
            except OSError:  # EIO: the pty's last writer closed
                data = b""
            if not data:
                sel.unregister(key.fd)
                open_ends -= 1
            elif key.fd == master:
                seen += data
            else:
                got += data
    os.close(master)
    rc = proc.wait(timeout=max(1.0, deadline - time.monotonic()))
    return rc, bytes(seen), bytes(got)
