"""The compiled filter kernels (numba) and the plain Python path (UWB_NO_JIT=1) give the same tracks.

The same equation code runs both ways (uwbcli.algorithms.jit); this runs every filter, with and without
gating, on a log with NLOS spikes, dropouts, a predict-only stretch, an out-of-order epoch and a long gap,
in this process (compiled when numba is installed) and in a subprocess with UWB_NO_JIT=1 (plain), and
compares every column, the history and the smoothed track to 1e-9. A short run stays plain and loads no numba;
a process that has run MIN_EPOCHS filter epochs compiles.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uwbcli.algorithms import REGISTRY, Tuning, jit
from uwbcli.algorithms.epochs import STATUS_NAMES
from uwbcli.algorithms.smoother import smooth_run

ROOT = Path(__file__).resolve().parents[2]
FILTERS = ["ekf", "ekf-ec", "ekf-c", "ckf", "ckf-c"]
TUNINGS = {"plain": Tuning(), "gated": Tuning(gate_sigma=3.0)}


def hard_log() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Anchors, times and ranges of a 30 s walk that exercises every branch of the state machine."""
    from uwbcli.localize import prepare_ranges
    from uwbcli.model import RangeTable
    from uwbcli.simulate import Scenario, simulate_walk

    sim = simulate_walk(Scenario(seed=5, duration_s=30.0, nlos_rate=0.08, nlos_mean_m=2.0))
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site)
    t, r = prep.t.copy(), prep.ranges.copy()
    rng = np.random.default_rng(5)
    r[rng.random(r.shape) < 0.1] = np.nan  # dropouts
    r[:3, 0] = np.nan  # two ranges: waiting for the first fix
    r[40:45] = np.nan  # predict only
    t[60] = t[59] - 0.05  # out of order
    t[150:] += 8.0  # a gap longer than MAX_GAP_S: restart
    r[150, 1:] = np.nan  # ... not solvable at once
    return prep.anchors_xy, t, r


def tracks() -> dict[str, np.ndarray]:
    anchors, t, r = hard_log()
    out: dict[str, np.ndarray] = {}
    for name in FILTERS:
        for label, tuning in TUNINGS.items():
            est = REGISTRY[name](anchors, tuning)
            run = est.run(t, r)
            key = f"{name}|{label}"
            for column, values in run.items():
                out[f"{key}|{column}"] = (np.array([STATUS_NAMES.index(s) for s in values], dtype=float)
                                          if column == "status" else np.asarray(values, dtype=float))
            hist = est.history_arrays()
            for column in ("x_prior", "P_prior", "x", "P"):
                out[f"{key}|history_{column}"] = hist[column]
            smooth = smooth_run(REGISTRY[name](anchors, tuning), t, r)
            out[f"{key}|smooth_x"] = np.asarray(smooth["x"], dtype=float)
            out[f"{key}|smooth_sx"] = np.asarray(smooth["sx"], dtype=float)
            stepped = REGISTRY[name](anchors, tuning)
            out[f"{key}|step_x"] = np.array([stepped.step(float(ti), ri)["x"] for ti, ri in zip(t[:200], r[:200])])
    return out


@pytest.mark.skipif(not jit.ENABLED, reason="numba is not installed (or UWB_NO_JIT is set): one path only")
def test_compiled_and_plain_paths_agree(tmp_path):
    plain_file = tmp_path / "plain.npz"
    env = dict(os.environ, UWB_NO_JIT="1")
    code = ("import sys, numpy as np; sys.path.insert(0, sys.argv[1]); from uwbcli.algorithms import jit; "
            "assert not jit.ENABLED; from tests.algorithms.test_jit import tracks; np.savez(sys.argv[2], **tracks())")
    subprocess.run([sys.executable, "-c", code, str(ROOT), str(plain_file)], check=True, env=env, cwd=ROOT)
    assert jit.compile_kernels() and jit.compiled()  # the log is shorter than MIN_EPOCHS: compile now
    compiled = tracks()
    with np.load(plain_file) as plain:
        assert set(plain.files) == set(compiled)
        for key in sorted(compiled):
            np.testing.assert_allclose(compiled[key], plain[key], rtol=0, atol=1e-9, equal_nan=True, err_msg=key)
    # the log reaches every status, and the gate rejects ranges
    for name in FILTERS:
        status = {STATUS_NAMES[int(s)] for s in compiled[f"{name}|gated|status"]}
        assert {"ok", "reinitialised", "waiting_for_fix", "predicted"} <= status, name
        assert np.nansum(compiled[f"{name}|gated|rejected"]) > 10, name


def _filter_run_in_a_process(epochs: int, min_epochs: int | None) -> list[str]:
    code = ("import sys, numpy as np; sys.path.insert(0, sys.argv[1]); from uwbcli.algorithms import REGISTRY, jit\n"
            "from tests.algorithms.test_jit import hard_log\n"
            "anchors, t, r = hard_log(); n = int(sys.argv[2])\n"
            "t = np.concatenate([t + k * (t[-1] - t[0] + 1.0) for k in range(n // len(t) + 1)])[:n]\n"
            "r = np.concatenate([r] * (n // len(r) + 1))[:n]\n"
            "run = REGISTRY['ekf-c'](anchors).run(t, r)\n"
            "print(jit.compiled(), 'numba' in sys.modules, int(np.isfinite(run['x']).sum()) > n // 2)")
    env = dict(os.environ, UWB_JIT_MIN_EPOCHS=str(min_epochs), UWB_NO_AOT="1")  # numba's JIT (test_aot.py: AOT)
    if min_epochs is None:  # the default threshold
        env.pop("UWB_JIT_MIN_EPOCHS")
    env.pop("UWB_NO_JIT", None)
    done = subprocess.run([sys.executable, "-c", code, str(ROOT), str(epochs)], check=True, env=env, cwd=ROOT,
                          capture_output=True, text=True)
    return done.stdout.split()


@pytest.mark.skipif(not jit.ENABLED, reason="numba is not installed (or UWB_NO_JIT is set): one path only")
def test_short_runs_stay_plain_and_long_runs_compile():
    assert _filter_run_in_a_process(100, 2000) == ["False", "False", "True"]
    assert _filter_run_in_a_process(300, 250) == ["True", "True", "True"]


@pytest.mark.skipif(not jit.ENABLED, reason="numba is not installed (or UWB_NO_JIT is set): one path only")
def test_the_default_threshold_keeps_a_minute_plain_and_compiles_a_chunk():
    """A one-minute log (600 epochs) stays plain; a log of one chunk (what the chunked localize and a run without
    history hand the kernels at once) compiles before its first chunk, so a long log runs no chunk plain."""
    from uwbcli.algorithms.tracking import RUN_BLOCK
    from uwbcli.localize.run import CHUNK

    assert jit.DEFAULT_MIN_EPOCHS <= min(CHUNK, RUN_BLOCK)
    assert _filter_run_in_a_process(600, None) == ["False", "False", "True"]
    assert _filter_run_in_a_process(min(CHUNK, RUN_BLOCK), None) == ["True", "True", "True"]
