"""Progress of the long solves (uwbcli.algorithms.progress): a callback's (done, total, stage) calls never go
back, keep one total and end at it; reporting changes no number of selfcal, the walk calibration, the
localize pass or the joint survey."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.progress import TOTAL, Work
from uwbcli.algorithms.selfcal import self_calibrate
from uwbcli.algorithms.survey.joint import WalkData, solve_joint, start_anchors
from uwbcli.calibrate import calibration_from_walk
from uwbcli.localize import prepare_ranges, run_method
from uwbcli.model import RangeTable
from uwbcli.simulate import Scenario, simulate_walk


class Calls(list):
    """A progress callback that keeps every call."""

    def __call__(self, done: int, total: int, stage: str) -> None:
        self.append((done, total, stage))


def check_calls(calls: Calls) -> list[str]:
    """The calls' invariants; returns the stages in the order they were first seen."""
    assert calls, "no progress was reported"
    done = [c[0] for c in calls]
    assert all(b >= a for a, b in zip(done, done[1:])), done
    assert {c[1] for c in calls} == {TOTAL}
    assert calls[-1][:2] == (TOTAL, TOTAL)
    return list(dict.fromkeys(c[2] for c in calls))


def run_plan(work: Work, tree: list, report: list[float]) -> None:
    """Walk a plan ``tree`` (a list of (weight, subtree) pairs; some parts taken twice), reporting fractions."""
    work.plan(*((f"p{k}", w) for k, (w, _) in enumerate(tree)))
    for k, (_, sub) in enumerate(tree):
        for _ in range(1 + k % 2):  # every odd part is done twice: a refit nobody planned
            part = work.part(f"p{k}")
            for f in report:
                part.at(f)
            if sub:
                run_plan(part, sub, report)
            part.finish()


plans = st.recursive(st.just([]), lambda sub: st.lists(st.tuples(st.floats(0.0, 100.0), sub), max_size=4),
                     max_leaves=12)


@examples(60)
@given(plans, st.lists(st.floats(-0.5, 1.5), max_size=5))
def test_any_plan_reports_monotone_to_the_total(tree: list, report: list[float]) -> None:
    calls = Calls()
    top = Work(calls)
    run_plan(top, tree, report)
    top.finish()
    check_calls(calls)


def test_parts_share_by_weight_and_a_part_done_again_shrinks_the_rest() -> None:
    calls = Calls()
    top = Work(calls).plan(("a", 1.0), ("b", 3.0))
    a = top.part("a")
    a.at(0.5)
    assert calls[-1] == (125, TOTAL, "a")  # a is a quarter: half of it is 12.5 %
    a.finish()
    again = top.part("a", "a again")  # a quarter of what is left (a's weight over a + b)
    again.finish()
    assert calls[-1] == (437, TOTAL, "a again")  # 25 % + 75 % / 4
    top.part("b").at(0.0)
    assert calls[-1][0] == 437
    parts = Work(Calls()).split([1.0, 1.0], ["x", "y"])  # lazy: y begins when it is taken
    x = next(parts)
    assert x.stage == "x"
    Work(None).plan(("a", 1.0)).part("a").finish()  # no callback: nothing to report, no error


def test_selfcal_reports_its_passes_and_gives_the_same_numbers() -> None:
    sim = simulate_walk(Scenario(duration_s=60.0, seed=3))
    tab = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
    xy = sim.site.anchor_xy()
    calls = Calls()
    with_bar = self_calibrate(tab.t, tab.ranges, xy, Tuning(), "huber", tab.anchors, progress=calls)
    plain = self_calibrate(tab.t, tab.ranges, xy, Tuning(), "huber", tab.anchors)
    stages = check_calls(calls)
    assert calls[0] == (0, TOTAL, "start") and len(calls) > 20
    order = ["start", "channels: problem", "channels: LM round 1", "channels: LM round 2", "channels: noise draws",
             "channels: bias draws", "track: LM round 1", "track: covariance"]
    assert [x for x in stages if x in order] == order
    for field in ("x", "y", "vx", "vy", "bias_m", "scale_factor_error", "sx", "sy", "bias_std_m"):
        assert np.array_equal(getattr(with_bar, field), getattr(plain, field), equal_nan=True), field
    assert with_bar.status == plain.status and with_bar.warnings == plain.warnings


def test_walk_calibration_and_localize_split_the_bar_by_tag() -> None:
    sim = simulate_walk(Scenario(duration_s=40.0, seed=4, tags=["T0", "T1"]))
    tab = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
    calls = Calls()
    cal, warnings = calibration_from_walk(tab, sim.site, Tuning(), "huber", progress=calls)
    stages = check_calls(calls)
    assert stages[:2] == ["tag T0", "tag T0: start"] and "tag T1: start" in stages
    first_t1 = next(c[0] for c in calls if c[2].startswith("tag T1"))
    assert 400 <= first_t1 <= 600  # two tags of about as many epochs: T1 begins half way
    plain, plain_warnings = calibration_from_walk(tab, sim.site, Tuning(), "huber")
    assert cal == plain and warnings == plain_warnings
    prepared = prepare_ranges(tab, sim.site)
    calls = Calls()
    track = run_method(prepared, "selfcal", progress=calls)
    assert check_calls(calls)[:2] == ["tag T0", "tag T0: start"]
    same = run_method(prepared, "selfcal")
    for c in track.columns:
        a, b = track.data[c], same.data[c]
        assert (list(a) == list(b)) if c in ("tag", "status") else np.array_equal(a, b, equal_nan=True), c
    calls = Calls()
    run_method(prepared, "ekf-c", progress=calls)  # a filter is not a batch solve: nothing reported
    assert calls == []


def test_joint_survey_reports_its_rounds_and_gives_the_same_anchors() -> None:
    room = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [5.0, 0.0], [10.0, 4.0]])
    rng = np.random.default_rng(5)
    t = np.arange(600) * 0.1
    p = np.column_stack([5 + 3 * np.cos(t / 3), 4 + 2 * np.sin(t / 3)])
    ranges = np.linalg.norm(p[:, None] - room[None], axis=2) + 0.2 + rng.normal(0, 0.05, (600, 6))
    data = WalkData(t, ranges, np.arange(6), np.zeros(6), np.full((600, 2), np.nan), np.zeros(0, int))
    free = np.zeros((6, 2), bool)
    free[3:] = True
    tuning = Tuning(range_sigma_m=0.05)
    calls = Calls()
    work = Work(calls).plan(("start", 1.0), ("joint", 2.0))
    start = start_anchors(data, np.where(free, 0.0, room), ~free.any(axis=1), tuning, work=work.part("start"))
    res = solve_joint(data, start, free, tuning, work=work.part("joint"))
    work.finish()
    stages = check_calls(calls)
    order = ["start: round 1", "start: round 2", "start: round 3", "joint: track", "joint: LM round 1",
             "joint: bias draws: noise draws", "joint: bias draws: bias draws", "joint: covariance"]
    assert [x for x in stages if x in order] == order
    plain = solve_joint(data, start_anchors(data, np.where(free, 0.0, room), ~free.any(axis=1), tuning), free,
                        tuning)
    assert np.array_equal(res.anchors_xy, plain.anchors_xy) and np.array_equal(res.cov, plain.cov)
