"""One BLAS thread by default: ``uwb`` sets the BLAS / OpenMP thread variables before numpy loads, unless the
user set one of them (or UWB_THREADS)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from uwbcli.cli.main import THREAD_VARIABLES, one_blas_thread


def test_defaults_to_one_thread_and_respects_the_user():
    env: dict[str, str] = {}
    one_blas_thread(env)
    assert env == {name: "1" for name in THREAD_VARIABLES}
    env = {"UWB_THREADS": "2"}
    one_blas_thread(env)
    assert env["OPENBLAS_NUM_THREADS"] == env["OMP_NUM_THREADS"] == "2"
    env = {"UWB_THREADS": "many"}  # not a count: the default
    one_blas_thread(env)
    assert env["OPENBLAS_NUM_THREADS"] == "1"
    env = {"OMP_NUM_THREADS": "4"}  # the user's own setting stands, and nothing else is set beside it
    one_blas_thread(env)
    assert env == {"OMP_NUM_THREADS": "4"}


def _threads_after_numpy(extra: dict[str, str]) -> int:
    code = ("from uwbcli.cli.main import one_blas_thread; one_blas_thread(); import numpy as np; "
            "np.ones((300, 300)) @ np.ones((300, 300)); import os; print(len(os.listdir('/proc/self/task')))")
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES and k != "UWB_THREADS"}
    env.update(extra)
    return int(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                              check=True).stdout)


@pytest.mark.skipif(not os.path.isdir("/proc/self/task") or (os.cpu_count() or 1) < 2,
                    reason="needs /proc and 2 cores to tell one BLAS thread from many")
def test_numpy_loads_with_one_blas_thread():
    assert _threads_after_numpy({}) == 1
    assert _threads_after_numpy({"UWB_THREADS": "2"}) >= 2
