"""A filter's history as row arrays (uwbcli/algorithms/history.py) and a run without history in blocks (issue 14
item 10: memory of whole-log work). Both must give exactly the rows of the plain whole-log run."""

from __future__ import annotations

import numpy as np
import pytest

from tests.algorithms.test_jit import FILTERS, TUNINGS, hard_log
from uwbcli.algorithms import REGISTRY, tracking
from uwbcli.algorithms.smoother import smooth_run, smooth_steps, smooth_track


def same(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(a[k] == b[k] if k == "status" else
                                      np.array_equal(a[k], b[k], equal_nan=True) for k in a)


@pytest.mark.parametrize("name", FILTERS)
def test_a_run_without_history_in_blocks_gives_the_same_rows(monkeypatch, name):
    anchors, t, r = hard_log()  # restarts, a gap, out-of-order and predict-only epochs
    for tuning in TUNINGS.values():
        whole = REGISTRY[name](anchors, tuning).run(t, r)
        monkeypatch.setattr(tracking, "RUN_BLOCK", 7)  # block edges everywhere, also inside a restart
        est = REGISTRY[name](anchors, tuning)
        est.keep_history = False
        assert same(est.run(t, r), whole)
        assert len(est.smoother_arrays()["t"]) == 0 and est.history == []
        monkeypatch.undo()


@pytest.mark.parametrize("name", FILTERS)
def test_history_arrays_steps_and_the_smoother_agree(name):
    anchors, t, r = hard_log()
    est = REGISTRY[name](anchors, TUNINGS["gated"])
    est.run(t[:150], r[:150])  # two calls: two chunks, concatenated on first read
    est.run(t[150:], r[150:])
    h = est.smoother_arrays()
    steps = est.history
    assert len(steps) == len(h["t"]) and sum(h["reset"]) >= 2
    for k in (0, 1, len(steps) // 2, len(steps) - 1):
        s = steps[k]
        assert s.t == h["t"][k] and s.reset == h["reset"][k]
        assert np.array_equal(s.x, h["x"][k]) and np.array_equal(s.P_prior, h["P_prior"][k])
    xs, Ps = smooth_steps(steps)  # the generic path (FilterStep objects, their own F) ...
    fast = smooth_track(est)  # ... and the arrays path (F from dt in the kernel)
    np.testing.assert_allclose(fast["x"], xs[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast["sx"], np.sqrt(Ps[:, 0, 0]), rtol=0, atol=1e-9)
    again = smooth_run(REGISTRY[name](anchors, TUNINGS["gated"]), t, r)
    assert np.isfinite(again["x"]).sum() == len(steps)
