"""uwbcli.localize: streaming equals the table path; multi-tag; NaN; 3D reduction; calibration; errors."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms import STREAMING_METHOD_NAMES
from uwbcli.errors import UwbError
from uwbcli.localize import Localizer, localize_epochs, localize_table, track_columns
from uwbcli.model import CalibrationTable, ChannelCalibration, Epoch, RangeTable, Site, horizontal_ranges
from uwbcli.simulate import Scenario, simulate_walk


@pytest.fixture(scope="module")
def two_tags():
    return simulate_walk(Scenario(seed=2, tags=["T0", "T1"], duration_s=10.0, dropout_rate=0.1))


@pytest.mark.parametrize("name", STREAMING_METHOD_NAMES)
def test_stream_equals_table(two_tags, name):
    sim = two_tags
    rows = list(localize_epochs(sim.epochs, sim.site, name))
    track = localize_table(RangeTable.from_epochs(sim.epochs), sim.site, name)
    assert len(rows) == len(track) == len(sim.epochs)
    assert [r["tag"] for r in rows] == track.data["tag"] == [e.tag for e in sim.epochs]
    assert list(rows[0]) == track.columns == track_columns(name, sim.site)
    np.testing.assert_allclose([r["x"] for r in rows], track.data["x"], atol=1e-9)
    assert [r["status"] for r in rows] == track.data["status"]
    for c in ("sx", "sy"):  # the reported sigma (the channels' term: one epoch at a time, or batched) agrees too
        np.testing.assert_allclose([r[c] for r in rows], track.data[c], atol=1e-9, equal_nan=True)


def test_each_tag_has_its_own_estimator(two_tags):
    loc = Localizer(two_tags.site, "ekf-c")
    for e in two_tags.epochs:
        loc.process(e)
    assert sorted(loc.estimators) == ["T0", "T1"]


def test_missing_ranges_and_empty_epochs():
    site = Site({"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (5.0, 8.0)})
    p = np.array([4.0, 3.0])
    full = {a: float(np.hypot(*(p - xy))) for a, xy in site.anchors.items()}
    epochs = [Epoch(0.0, "T", full), Epoch(0.1, "T", {"A0": full["A0"]}), Epoch(0.2, "T", {}),
              Epoch(0.3, "T", full)]
    free = list(localize_epochs(epochs, site, "dsrm"))
    assert [r["status"] for r in free] == ["ok", "too_few_ranges", "too_few_ranges", "ok"]
    assert np.isnan(free[1]["x"]) and np.isnan(free[2]["y"])
    filt = list(localize_epochs(epochs, site, "ekf"))
    # the first fix and the track after it are on probation (epochs.settle): suspect, a one-range epoch too
    assert [r["status"] for r in filt] == ["suspect", "suspect", "predicted", "suspect"]


def test_3d_anchors_reduce_to_horizontal_ranges():
    xy = {"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (5.0, 8.0), "A3": (0.0, 8.0)}
    z = {"A0": 2.5, "A1": 2.0, "A2": 2.6, "A3": 2.1}
    site3 = Site({a: (*xy[a], z[a]) for a in xy}, tag_height=1.0)
    p = np.array([3.0, 4.0])
    r3 = {a: float(np.sqrt(np.sum((p - xy[a]) ** 2) + (z[a] - 1.0) ** 2)) for a in xy}
    row = next(localize_epochs([Epoch(0.0, "T", r3)], site3, "ils"))
    assert np.hypot(row["x"] - 3, row["y"] - 4) < 1e-6
    with pytest.raises(UwbError, match="tag height"):
        Localizer(Site(site3.anchors), "ils")
    # an explicit height wins over the site's
    row = next(localize_epochs([Epoch(0.0, "T", r3)], site3, "ils", tag_height=1.5))
    assert np.hypot(row["x"] - 3, row["y"] - 4) > 1e-3
    assert horizontal_ranges(np.array([0.5]), np.array([2.0]), 1.0)[0] == 0.0  # clamped, not NaN


def test_calibration_before_reduction_and_missing_channels():
    site = Site({"A0": (0.0, 0.0, 2.0), "A1": (10.0, 0.0, 2.0), "A2": (5.0, 8.0, 2.0)}, tag_height=1.0)
    p = np.array([4.0, 3.0])
    true = {a: float(np.sqrt(np.sum((p - c[:2]) ** 2) + 1.0)) for a, c in site.anchors.items()}
    cal = CalibrationTable([ChannelCalibration("T", "A0", 0.02, 0.3), ChannelCalibration("T", "A1", 0.01, 0.2)])
    measured = {"A0": 1.02 * true["A0"] + 0.3, "A1": 1.01 * true["A1"] + 0.2, "A2": true["A2"]}
    loc = Localizer(site, "ils", calibration=cal)
    row = loc.process(Epoch(0.0, "T", measured))
    assert np.hypot(row["x"] - 4, row["y"] - 3) < 1e-6
    assert loc.new_missing_channels() == [("T", "A2")]
    loc.process(Epoch(0.1, "T", measured))
    assert loc.new_missing_channels() == []


def test_unknown_anchor_is_an_error():
    site = Site({"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (5.0, 8.0)})
    with pytest.raises(UwbError, match="'A9'"):
        list(localize_epochs([Epoch(0.0, "T", {"A0": 1.0, "A9": 2.0})], site, "ils"))
    table = RangeTable.from_epochs([Epoch(0.0, "T", {"A0": 1.0, "A9": 2.0})])
    with pytest.raises(UwbError, match=r"ranges to anchor\(s\) A9 that the site does not define"):
        localize_table(table, site, "ils")  # a whole log: prepare_ranges names every unknown anchor


def test_unknown_method_lists_the_names():
    site = Site({"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (5.0, 8.0)})
    with pytest.raises(UwbError, match="ckf-c"):
        Localizer(site, "nope")


@pytest.mark.parametrize("name", STREAMING_METHOD_NAMES)
def test_as_available_equals_epoch_by_epoch(two_tags, name):
    """Epochs arriving in bursts of varied size (a reader thread, chunks of what has arrived) give the rows of
    epoch-by-epoch streaming; a reading error comes after the rows of every epoch read before it."""
    import time

    from uwbcli.localize import localize_as_available

    sim = two_tags

    def bursts():
        for i, e in enumerate(sim.epochs):
            if i % 37 == 0:
                time.sleep(0.002)  # let the consumer catch up: the next chunk starts small
            yield e

    expected = list(localize_epochs(sim.epochs, sim.site, name))
    got = list(localize_as_available(bursts(), Localizer(sim.site, name), max_chunk=50))
    assert [r["tag"] for r in got] == [r["tag"] for r in expected]
    np.testing.assert_allclose([r["x"] for r in got], [r["x"] for r in expected], atol=1e-9)
    assert [r["status"] for r in got] == [r["status"] for r in expected]


def test_as_available_reports_a_read_error_after_the_rows_before_it(two_tags):
    from uwbcli.localize import localize_as_available

    sim = two_tags

    def broken():
        yield from sim.epochs[:25]
        raise UwbError("cut", source="x.csv", line=27)

    rows = []
    with pytest.raises(UwbError, match="cut"):
        for row in localize_as_available(broken(), Localizer(sim.site, "ekf-c")):
            rows.append(row)
    assert len(rows) == 25


@pytest.mark.parametrize("name", ["ils", "ekf-c"])
def test_chunks_equal_one_run_per_tag(two_tags, name):
    """The chunked stream (small chunks, two interleaved tags) gives the rows of one ``run`` per tag."""
    from uwbcli.localize import localize_chunks

    sim = two_tags
    loc = Localizer(sim.site, name)
    rows = list(localize_chunks(sim.epochs, loc, chunk=17))
    track = localize_table(RangeTable.from_epochs(sim.epochs), sim.site, name)
    assert [r["tag"] for r in rows] == track.data["tag"]
    np.testing.assert_allclose([r["x"] for r in rows], track.data["x"], atol=1e-9)
    np.testing.assert_allclose([r["sx"] for r in rows], track.data["sx"], atol=1e-9, equal_nan=True)
    assert [r["status"] for r in rows] == track.data["status"]
    assert loc.count == len(rows) and loc.fixes == int(np.isfinite(track.data["x"]).sum())


def test_from_epochs_with_given_anchors_drops_the_others():
    epochs = [Epoch(0.0, "T", {"A1": 1.0, "A9": 2.0}), Epoch(0.1, "T", {"A0": 3.0})]
    table = RangeTable.from_epochs(epochs, ["A0", "A1"])
    assert table.anchors == ["A0", "A1"]
    np.testing.assert_array_equal(table.ranges, [[np.nan, 1.0], [3.0, np.nan]])
    assert RangeTable.from_epochs(epochs).anchors == ["A1", "A9", "A0"]
    assert RangeTable.from_epochs([]).ranges.shape == (0, 0)


@pytest.mark.parametrize("method, smooth, mode", [("ils", False, "chunked"), ("ekf-c", True, "offline"),
                                                  ("selfcal", False, "offline")])
def test_localize_run_fills_its_summary(tmp_path, two_tags, method, smooth, mode):
    from uwbcli.io.rangelog_write import CsvRangeLogWriter
    from uwbcli.localize import LocalizeRun

    sim = two_tags
    log = tmp_path / "two.csv"
    with open(log, "w") as out:
        writer = CsvRangeLogWriter(out, sim.site.anchor_ids, with_point=False)
        for e in sim.epochs:
            writer.write(e)
    run = LocalizeRun(sim.site, method, smooth=smooth)
    assert run.mode == mode
    rows = list(run.rows(str(log)))
    s = run.summary
    assert s.epochs == len(rows) == len(sim.epochs) and s.tags == ["T0", "T1"]
    assert s.fixes == sum(1 for r in rows if r["x"] == r["x"]) and s.fix_share == s.fixes / s.epochs
    assert s.name == method + ("+rts" if smooth else "") and not s.truncated and s.missing_channels == []
    assert list(rows[0]) == run.columns


def test_smoothing_a_model_free_method_is_one_rule(two_tags):
    from uwbcli.localize import LocalizeRun, SmoothNeedsFilterError, prepare_ranges, run_method

    with pytest.raises(SmoothNeedsFilterError, match="--smooth applies to the filter methods .*not to dsrm"):
        LocalizeRun(two_tags.site, "dsrm", smooth=True)
    prepared = prepare_ranges(RangeTable.from_epochs(two_tags.epochs), two_tags.site)
    with pytest.raises(SmoothNeedsFilterError):
        run_method(prepared, "ils", smooth=True)
    assert LocalizeRun(two_tags.site, "ekf", streaming=True).mode == "live"


@pytest.mark.parametrize("fmt", ["csv", "mcap"])
def test_localize_run_blocks_are_the_whole_log_run_and_stop_at_a_bad_line(tmp_path, two_tags, fmt, monkeypatch):
    """LocalizeRun.blocks (chunks of 64 here): block columns as arrays and lists, the rows of one run over the
    whole log; a CSV's bad line: the blocks of every row before it, then the error naming it."""
    from uwbcli.io.rangelog_write import write_range_log
    from uwbcli.localize import LocalizeRun
    from uwbcli.localize import run as run_module

    monkeypatch.setattr(run_module, "CHUNK", 64)
    sim = two_tags
    log = tmp_path / f"two.{fmt}"
    write_range_log(sim.epochs, str(log), fmt, sim.site.anchor_ids if fmt == "csv" else None)
    run = LocalizeRun(sim.site, "ekf-c")
    blocks = list(run.blocks(str(log)))
    assert [len(b["t"]) for b in blocks[:-1]] == [64] * (len(blocks) - 1)
    for b in blocks:
        assert list(b) == run.columns and isinstance(b["t"], np.ndarray) and isinstance(b["status"], list)
        assert isinstance(b["tag"], list) and all(isinstance(b[c], np.ndarray) for c in run.columns[2:-1])
    whole = localize_table(RangeTable.from_epochs(sim.epochs), sim.site, "ekf-c")
    assert sum((b["tag"] for b in blocks), []) == whole.data["tag"]
    np.testing.assert_allclose(np.concatenate([b["x"] for b in blocks]), whole.data["x"], atol=1e-9)
    assert run.summary.epochs == len(sim.epochs) and run.summary.fixes == int(np.isfinite(whole.data["x"]).sum())
    if fmt == "csv":
        lines = log.read_text().splitlines(keepends=True)
        lines[101] = lines[101].replace(",T", ",T/", 1)  # epoch 101 (line 102): a bad tag
        log.write_text("".join(lines))
        run, got = LocalizeRun(sim.site, "ekf-c"), []
        with pytest.raises(UwbError, match=r"two.csv:102: tag: tag id 'T/"):
            for b in run.blocks(str(log)):
                got.extend(b["tag"])
        assert got == whole.data["tag"][:100]


@pytest.mark.skipif(not hasattr(__import__("signal"), "pthread_sigmask"), reason="POSIX thread signal masks")
def test_as_available_reader_thread_takes_no_stop_signal(two_tags):
    """The reader thread blocks SIGINT, SIGTERM and SIGHUP, so the kernel hands a stop to the main thread,
    whose wait on the queue it interrupts (taken by the reader, blocked in a read, it woke neither thread)."""
    import signal
    import threading

    from uwbcli.io.stops import STOP_SIGNALS
    from uwbcli.localize import localize_as_available

    sim = two_tags
    masks = []

    def epochs():
        masks.append((threading.current_thread() is threading.main_thread(),
                      signal.pthread_sigmask(signal.SIG_BLOCK, [])))
        yield from sim.epochs[:20]

    rows = list(localize_as_available(epochs(), Localizer(sim.site, "ekf-c")))
    assert len(rows) == 20
    (in_main, mask), = masks
    assert not in_main and set(STOP_SIGNALS) <= mask
    assert not set(STOP_SIGNALS) & signal.pthread_sigmask(signal.SIG_BLOCK, [])  # the main thread's are open


def _per_tag_and_batched(sim, name, tags):
    """A log's epochs retagged round-robin over ``tags``: run_per_tag's columns, each tag alone (a custom
    ``run`` keeps the per-tag path) and as run_per_tag chooses."""
    from uwbcli.localize import method_class, prepare_ranges, run_per_tag

    table = RangeTable.from_epochs(sim.epochs)
    table = table.replace(tags=[tags[i % len(tags)] for i in range(len(table))])
    prep = prepare_ranges(table, sim.site)
    cls = method_class(name)
    ranges = prep.ranges_for(cls.slant_ranges)
    made: list[list[str]] = [[], []]

    def estimator(which):
        def make(tag):
            made[which].append(tag)
            return cls(prep.anchors_xy, None, prep.anchor_ids, anchor_dz=prep.anchor_dz)
        return make

    alone = run_per_tag(prep.t, prep.tags, ranges, estimator(0), run=lambda est, t, r: est.run(t, r))
    chosen = run_per_tag(prep.t, prep.tags, ranges, estimator(1))
    assert made[0] == list(dict.fromkeys(prep.tags))  # alone: every tag's estimator, in first-seen order
    assert made[1] == made[0][:1]  # batched: the first tag's, which serves every tag (one made, not thousands)
    return alone, chosen


@pytest.mark.parametrize("name", sorted(__import__("uwbcli.localize.methods", fromlist=["x"]).MEMORYLESS))
def test_memoryless_methods_batch_every_tag_in_one_call_with_the_same_fixes(two_tags, name):
    """localize/methods.MEMORYLESS: their epochs of every tag go through one ``run`` (a log of many tags pays a
    call's fixed cost once): the statuses are those of each tag's own run, the numbers too but for the last
    bits of a sum (Gauss-Newton's working set adds its terms in an order that depends on the set's size:
    algorithms/gauss_newton.py), far below a track's 6 decimals."""
    alone, chosen = _per_tag_and_batched(two_tags, name, [f"T{k}" for k in range(13)])
    assert list(chosen) == list(alone)
    for c, values in alone.items():
        if c == "status":
            assert list(chosen[c]) == list(values)
        else:
            np.testing.assert_allclose(np.asarray(chosen[c], dtype=float), values, rtol=0, atol=1e-12, err_msg=c)


def test_ds_is_not_memoryless(two_tags):
    """ds picks between its roots by nearness to the tag's previous fix: one call over two tags' epochs gives
    other fixes than each tag's own run (so MEMORYLESS leaves it out)."""
    from uwbcli.localize import method_class
    from uwbcli.localize.methods import memoryless

    cls = method_class("ds")
    table = RangeTable.from_epochs(two_tags.epochs, two_tags.site.anchor_ids)
    whole = cls(two_tags.site.anchor_xy(), None, two_tags.site.anchor_ids).run(table.t, table.ranges)["x"]
    per_tag = np.full(len(table), np.nan)
    for tag in table.tag_ids():
        rows = np.flatnonzero(np.array(table.tags) == tag)
        est = cls(two_tags.site.anchor_xy(), None, two_tags.site.anchor_ids)
        per_tag[rows] = est.run(table.t[rows], table.ranges[rows])["x"]
    assert np.nanmax(np.abs(whole - per_tag)) > 1.0  # another root at some epochs
    assert not memoryless(cls) and memoryless(method_class("ils"))
