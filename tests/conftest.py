"""Shared test helpers: run the installed `uwb` entry point as a real process."""

from __future__ import annotations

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


def uwb_executable() -> str:
    """The installed console script (next to this Python first, so a venv's `uwb` wins)."""
    beside = Path(sys.executable).with_name("uwb")
    if beside.exists():
        return str(beside)
    found = shutil.which("uwb")
    if found is None:
        pytest.fail("the `uwb` entry point is not installed (pip install -e '.[test]')")
    return found


def run_uwb(*args: str, input: bytes | None = None, cwd: Path | None = None, timeout: float = 120,
            env: dict | None = None) -> subprocess.CompletedProcess:
    """Run `uwb ARGS` and capture stdout/stderr as bytes."""
    full_env = dict(os.environ)
    full_env.pop("PYTHONUNBUFFERED", None)
    if env:
        full_env.update(env)
    return subprocess.run([uwb_executable(), *map(str, args)], input=input, capture_output=True, cwd=cwd,
                          timeout=timeout, env=full_env)


@pytest.fixture
def uwb():
    """`uwb(*args, input=b"...")` -> CompletedProcess (stdout/stderr bytes)."""
    return run_uwb
