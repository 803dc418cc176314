"""Swapped anchor ids (`uwb simulate --swap A0,A1`, or two labels exchanged in the site file): each epoch is nearly
consistent with the exchanged site, so the per-epoch tests passed fixes metres off as `ok`. `uwb localize` and
`uwb bench` run the doctor's swap test (uwbcli/localize/swapcheck.py) and make no fix `ok` then, with one
warning; a clean log is left alone (docs/algorithms.md "Swapped anchor ids")."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.cli.swap_bench import ok_fixes_swapped_and_clean
from tests.conftest import SAMPLES, run_uwb

FOUR = ("--anchors", "4", "--layout", "corners", "--seed", "3", "--log-format", "csv")
WARNING = "A0 and A1 look swapped"


@pytest.fixture(scope="module")
def walks(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A clean 4-corner walk and the same walk with A0 and A1's ranges exchanged (600 epochs each)."""
    root = tmp_path_factory.mktemp("swap")
    for name, extra in (("clean", ()), ("swapped", ("--swap", "A0,A1"))):
        done = run_uwb("simulate", "-d", root / name, *FOUR, *extra)
        assert done.returncode == 0, done.stderr
    return root


def _track(path: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return (np.array([float(r["t"]) for r in rows]), np.array([[float(r["x"] or "nan"), float(r["y"] or "nan")]
                                                                for r in rows]), [r["status"] for r in rows])


def _ok_errors(track: Path, truth: Path) -> np.ndarray:
    """How far each `ok` fix lies from the truth (interpolated at its time)."""
    t, xy, status = _track(track)
    with truth.open() as f:
        rows = list(csv.DictReader(f))
    tt = np.array([float(r["t"]) for r in rows])
    tx, ty = (np.array([float(r[c]) for r in rows]) for c in ("x", "y"))
    ok = np.array(status) == "ok"
    return np.hypot(xy[ok, 0] - np.interp(t[ok], tt, tx), xy[ok, 1] - np.interp(t[ok], tt, ty))


def _localize(sim: Path, out: Path, *options: str, stdin: bool = False) -> str:
    log = sim / "walk.csv"
    done = run_uwb("localize", "-" if stdin else log, "--site", sim / "site.json", "--algo", "ckf-c", "-o", out,
                   *options, input=log.read_bytes() if stdin else None)
    assert done.returncode == 0, done.stderr
    return done.stderr.decode()


def test_a_swapped_walk_has_no_ok_fix_and_one_warning(walks: Path, tmp_path: Path) -> None:
    sim = walks / "swapped"
    err = _localize(sim, tmp_path / "track.csv")
    assert err.count(WARNING) == 1 and "exchange them in the site file" in err and "uwb doctor" in err
    _, xy, status = _track(tmp_path / "track.csv")
    assert "ok" not in status and status.count("suspect") > 500 and np.isfinite(xy).all(axis=1).sum() > 500
    # what the test is for: without it the same rows are ok, metres off
    unchecked = _localize(sim, tmp_path / "unchecked.csv", "--no-swap-check")
    assert WARNING not in unchecked
    errors = _ok_errors(tmp_path / "unchecked.csv", sim / "truth.csv")
    assert len(errors) > 400 and errors.max() > 3.0


def test_live_the_rows_after_the_test_are_not_ok(walks: Path, tmp_path: Path) -> None:
    """Piped in, the test is made on the first 400 epochs with 3 ranges; the rows before the 400th keep their
    status however the pipe's bytes arrived (review: it said "every fix" after ok rows were written; a test on
    whole blocks made which rows depend on the pipe's timing)."""
    err = _localize(walks / "swapped", tmp_path / "live.csv", stdin=True)
    assert err.count(WARNING) == 1
    _, _, status = _track(tmp_path / "live.csv")
    with (walks / "swapped" / "walk.csv").open() as f:
        usable = [sum(v != "" for v in row[2:]) >= 3 for row in list(csv.reader(f))[1:]]
    last = [i for i, u in enumerate(usable) if u][399]  # the row of the test's 400th epoch
    said = re.search(r"every fix from row (\d+) on is suspect \(the (\d+) rows before the test's last epoch keep",
                     err)
    assert said is not None and (int(said[1]), int(said[2])) == (last + 1, last), err
    assert "ok" not in status[last:] and status[last:].count("suspect") > 150 and "ok" in status[:last]


@pytest.mark.parametrize("log, site, swapped", [
    ("calibration/calibration.csv", "site.json", False),  # a CI run flagged it once: every ok suspect, 639 of 639
    ("swapped", None, True)])
def test_live_rows_do_not_depend_on_how_the_blocks_cut_the_log(walks: Path, log: str, site: str | None,
                                                               swapped: bool) -> None:
    """A live run's reader thread hands over what it has parsed so far, so its blocks follow the pipe's timing:
    the statuses must not. A test on each whole block tested 0.96-1.31 ratios on the static calibration log
    (seeds 28 and 33 below flagged it); now every cut gives the one-epoch-a-block statuses."""
    import random

    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.site import read_site
    from uwbcli.localize.localizer import Localizer, localize_block
    from uwbcli.localize.swapwatch import SwapWatch
    from uwbcli.model import RangeTable

    path = SAMPLES / "sim" / log if site else walks / log / "walk.csv"
    epochs = list(read_range_log(str(path)))
    site_of = read_site(str(SAMPLES / "sim" / site if site else walks / log / "site.json"))

    def statuses(sizes: list[int]) -> tuple[list[str], bool]:
        loc = Localizer(site_of, "ils", history=False)
        prep = loc.prepare
        loc.swap = SwapWatch(prep.anchor_ids, prep.anchors_xy, live=True, calibrated=prep.calibrated_over)
        out: list[str] = []
        i = k = 0
        while i < len(epochs):
            n = sizes[k % len(sizes)]
            out += localize_block(RangeTable.from_epochs(epochs[i:i + n]), loc)["status"]
            i, k = i + n, k + 1
        return out, loc.swap.swapped

    one, flagged = statuses([1])
    assert flagged == swapped and (one.count("ok") > 100) != swapped
    for seed in (28, 33, 1, 2):
        rng = random.Random(seed)
        assert statuses([rng.randint(1, 120) for _ in range(len(epochs))]) == (one, flagged), seed
    assert statuses([len(epochs)]) == (one, flagged)


def test_a_clean_walk_is_left_alone(walks: Path, tmp_path: Path) -> None:
    sim = walks / "clean"
    err = _localize(sim, tmp_path / "track.csv")
    assert "swapped" not in err
    _, _, status = _track(tmp_path / "track.csv")
    assert status.count("ok") > 0.97 * len(status)


def test_bench_scores_no_ok_fix_on_a_swapped_walk_and_keeps_a_clean_one(walks: Path, tmp_path: Path) -> None:
    counts = ok_fixes_swapped_and_clean(walks, tmp_path, "ils-c,ekf", WARNING)
    assert counts["swapped"] == {"ils-c": 0, "ekf": 0}
    assert min(counts["clean"].values()) > 500


def test_the_real_trek1000_log_with_two_labels_exchanged_in_its_site(tmp_path: Path) -> None:
    """The shipped TREK1000 capture (4 anchors, 20 s) against its site with A0 and A1's positions exchanged: the
    same fault as the log's A0 and A1 ids swapped (/tmp/RT/real/trek_swap01.csv of the fault sweep)."""
    log = tmp_path / "t0.mcap"
    done = run_uwb("record", "--input", SAMPLES / "captures" / "trek1000_tag_t0.txt", "-o", log)
    assert done.returncode == 0, done.stderr
    site = json.loads((SAMPLES / "captures" / "site.json").read_text())
    site["anchors"]["A0"], site["anchors"]["A1"] = site["anchors"]["A1"], site["anchors"]["A0"]
    (tmp_path / "site.json").write_text(json.dumps(site))
    for site_path, swapped in ((tmp_path / "site.json", True), (SAMPLES / "captures" / "site.json", False)):
        done = run_uwb("localize", log, "--site", site_path, "--algo", "ils", "-o", tmp_path / "track.csv")
        assert done.returncode == 0, done.stderr
        assert (WARNING in done.stderr.decode()) == swapped
        _, _, status = _track(tmp_path / "track.csv")
        assert ("ok" in status) != swapped


def test_live_a_first_spell_without_movement_is_tested_again_on_more_epochs() -> None:
    """The shipped LIAS clip (8 anchors, 100 Hz, 3 tags) with A0 and A1 exchanged in its site, fed as a live
    run's blocks of 50 epochs: its first 400 epochs hardly move (0.30 m RMS by the ranges' spread, under the
    0.5 m static limit: not tested), the test is made again on twice the epochs (0.50 m) and finds the pair."""
    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.site import parse_site
    from uwbcli.localize.ranges import prepare_ranges
    from uwbcli.localize.swapwatch import SwapWatch
    from uwbcli.model import RangeTable

    doc = json.loads((SAMPLES / "lias" / "site.json").read_text())
    doc["anchors"]["A0"], doc["anchors"]["A1"] = doc["anchors"]["A1"], doc["anchors"]["A0"]
    log = str(SAMPLES / "lias" / "dynamic-ranges.csv")
    prepared = prepare_ranges(RangeTable.from_epochs(list(read_range_log(log))), parse_site(doc, "site"), None, 0.97)
    watch = SwapWatch(prepared.anchor_ids, prepared.anchors_xy, live=True)
    decided_at = None
    for k in range(0, 3200, 50):
        watch.feed(prepared.ranges[k:k + 50])
        if watch.decided:
            decided_at = k + 50
            break
    assert decided_at is not None and decided_at > 400 and watch.swapped
    assert watch.result is not None and (watch.result.first, watch.result.second) == ("A0", "A1")
    usable = np.flatnonzero(np.isfinite(prepared.ranges).sum(axis=1) >= 3)
    assert watch.before == usable[799]  # the test's last epoch: the 800th with 3 ranges, in the block that decided
    cut = watch.before - (decided_at - 50)
    assert watch.statuses(["ok"] * 50) == ["ok"] * cut + ["suspect"] * (50 - cut)
    watch.feed(prepared.ranges[decided_at:decided_at + 2])  # a later block: every ok
    assert watch.statuses(["ok", "predicted"]) == ["suspect", "predicted"]


def _watched(prepared: Any, sizes: list[int]) -> tuple[Any, list[str]]:
    """A live run's swap watch fed ``prepared``'s ranges in blocks of ``sizes`` (then the log's end), and the
    statuses it gives every row (each ``ok`` before)."""
    from uwbcli.localize.swapwatch import SwapWatch

    watch = SwapWatch(prepared.anchor_ids, prepared.anchors_xy, live=True)
    out: list[str] = []
    i = 0
    for n in sizes:
        watch.feed(prepared.ranges[i:i + n])
        out += watch.statuses(["ok"] * len(prepared.ranges[i:i + n]))
        i += n
    watch.finish()
    return watch, out


def _verdict(watch: Any, out: list[str]) -> tuple[bool, int, str | None, list[str]]:
    return watch.swapped, watch.before, watch.warning("log"), out


def test_live_a_first_block_past_the_window_still_tests_again_on_more_epochs() -> None:
    """A file piped in reaches the reader's blocks of 4096 epochs at once: the first 400 epochs of the swapped
    LIAS clip hardly move, and the test must still be made again on the first 800 (review: the first block
    reached the window, so the untestable test on 400 decided the run: no warning, 4418 ok fixes on the
    swapped site out of `cat dynamic-ranges.csv | uwb localize -`)."""
    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.site import parse_site
    from uwbcli.localize.ranges import prepare_ranges
    from uwbcli.model import RangeTable

    doc = json.loads((SAMPLES / "lias" / "site.json").read_text())
    doc["anchors"]["A0"], doc["anchors"]["A1"] = doc["anchors"]["A1"], doc["anchors"]["A0"]
    log = str(SAMPLES / "lias" / "dynamic-ranges.csv")
    prepared = prepare_ranges(RangeTable.from_epochs(list(read_range_log(log))), parse_site(doc, "site"), None, 0.97)
    n = len(prepared.ranges)
    usable = np.flatnonzero(np.isfinite(prepared.ranges).sum(axis=1) >= 3)
    small = _verdict(*_watched(prepared, [50] * (n // 50 + 1)))
    assert small[0] and small[1] == usable[799]
    for sizes in ([4096, n], [n], [usable[799], n], [usable[799] + 1, n]):
        assert _verdict(*_watched(prepared, sizes)) == small, sizes


def test_live_a_window_short_of_epochs_marks_from_the_same_row_however_cut(walks: Path) -> None:
    """The window (4096 rows) reached before 400 epochs with 3 ranges: the test is made on those it has, and
    the rows it marks, and the row the warning names, are the same wherever a block ends (review: from the last
    usable row when it was in the deciding block, else from the window's last row)."""
    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.site import read_site
    from uwbcli.localize.ranges import prepare_ranges
    from uwbcli.model import RangeTable

    sim = walks / "swapped"
    prepared = prepare_ranges(RangeTable.from_epochs(list(read_range_log(str(sim / "walk.csv")))),
                              read_site(str(sim / "site.json")), None, None)
    ranges = np.tile(prepared.ranges, (8, 1))[:4500]
    ranges[300:, 2:] = np.nan  # 300 epochs with 3 ranges, then 2 ranges a row
    prepared.ranges = ranges
    whole = _verdict(*_watched(prepared, [4500]))
    assert whole[0] and whole[1] == 4095, whole[:3]
    for sizes in ([300, 4200], [301, 4199], [1000, 3500], [4095, 405], [4096, 404], [7] * 643):
        assert _verdict(*_watched(prepared, sizes)) == whole, sizes


def test_the_exchange_the_test_names_is_not_accused_back(walks: Path, tmp_path: Path) -> None:
    """Symmetry: the swapped walk's site with A0 and A1 exchanged, as the warning advises, is the right site for
    that log; the test (each site scored at its own bias per anchor) does not accuse it back, and its `ok` fixes
    are where the tag was."""
    sim = walks / "swapped"
    site = json.loads((sim / "site.json").read_text())
    site["anchors"]["A0"], site["anchors"]["A1"] = site["anchors"]["A1"], site["anchors"]["A0"]
    (tmp_path / "site.json").write_text(json.dumps(site))
    done = run_uwb("localize", sim / "walk.csv", "--site", tmp_path / "site.json", "--algo", "ckf-c",
                   "-o", tmp_path / "track.csv")
    assert done.returncode == 0, done.stderr
    assert "swap" not in done.stderr.decode()
    errors = _ok_errors(tmp_path / "track.csv", sim / "truth.csv")
    assert len(errors) > 550 and errors.max() < 1.5


def _lias_head(path: Path, rows: int, exchange: tuple[str, str] | None) -> Path:
    """The first ``rows`` epochs of the shipped LIAS clip, with two anchors' range columns exchanged."""
    with (SAMPLES / "lias" / "dynamic-ranges.csv").open() as f:
        table = list(csv.reader(f))
    header, body = table[0], table[1:rows + 1]
    if exchange is not None:
        i, j = (header.index(a) for a in exchange)
        for r in body:
            r[i], r[j] = r[j], r[i]
    with path.open("w", newline="") as f:
        csv.writer(f).writerows([header, *body])
    return path


def test_a_swap_that_draws_the_fixes_together_is_still_tested(tmp_path: Path) -> None:
    """The shipped LIAS clip's first 1500 epochs with A1 and A3's ranges exchanged: the site's fixes draw
    together (0.28 m RMS, under the 0.5 m static limit: the log was taken for a still tag and its fixes left
    `ok`), but the ranges' own spread (0.81 m, the same whatever the labels) says the tag moves: the pair is
    found; the clean window is left alone."""
    site = SAMPLES / "lias" / "site.json"
    for exchange in (("A1", "A3"), None):
        log = _lias_head(tmp_path / "head.csv", 1500, exchange)
        done = run_uwb("localize", log, "--site", site, "--algo", "ils-c", "-o", tmp_path / "track.csv")
        assert done.returncode == 0, done.stderr
        assert ("A1 and A3 look swapped" in done.stderr.decode()) == (exchange is not None)
        assert (exchange is None) or "swap" in done.stderr.decode()
        _, _, status = _track(tmp_path / "track.csv")
        assert ("ok" in status) == (exchange is None)


def test_a_still_tag_with_nlos_spikes_is_not_tested(tmp_path: Path) -> None:
    """A still tag whose ranges have 10 % NLOS spikes: a plain variance of its ranges reads 0.56 m of movement
    (above the 0.5 m static limit, where an exchange can fit one point's errors better), the interquartile one
    0.17 m: not tested, never accused."""
    done = run_uwb("simulate", "-d", tmp_path / "still", "--anchors", "4", "--static", "5", "4", "--nlos-rate", "0.1",
                   "--log-format", "csv")
    assert done.returncode == 0, done.stderr
    err = _localize(tmp_path / "still", tmp_path / "track.csv")
    assert "swap" not in err
    _, _, status = _track(tmp_path / "track.csv")
    assert "ok" in status


def test_live_the_test_judges_the_table_on_its_own_epochs_however_cut(walks: Path, tmp_path: Path) -> None:
    """Whether the tested ranges are calibrated (what "cannot tell" advises, and the rival rule) is judged on the
    log's rows up to the test's last epoch: a table lacking T0-A3, with A3 silent until row 450, is calibrated for
    the first 400 epochs whatever the block held after them (the whole block's channels made a one-block cut
    read uncalibrated, one epoch a block calibrated)."""
    import random

    from uwbcli.io.calibration_file import read_calibration
    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.site import read_site
    from uwbcli.localize.localizer import Localizer, localize_block
    from uwbcli.localize.swapwatch import SwapWatch
    from uwbcli.model import RangeTable

    sim = walks / "swapped"
    with (sim / "walk.csv").open() as f:
        rows = list(csv.reader(f))
    a3 = rows[0].index("A3")
    for row in rows[1:451]:
        row[a3] = ""
    with (tmp_path / "late.csv").open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    doc = json.loads((sim / "errors.json").read_text())
    doc["channels"] = [c for c in doc["channels"] if c["anchor"] != "A3"]
    (tmp_path / "partial.json").write_text(json.dumps(doc))
    site, table = read_site(str(sim / "site.json")), read_calibration(str(tmp_path / "partial.json"))
    epochs = list(read_range_log(str(tmp_path / "late.csv")))

    def cut(sizes: list[int]) -> tuple[bool | None, list[str]]:
        loc = Localizer(site, "ils", None, table, history=False)
        prep = loc.prepare
        loc.swap = SwapWatch(prep.anchor_ids, prep.anchors_xy, live=True, calibrated=prep.calibrated_over)
        status: list[str] = []
        i = k = 0
        while i < len(epochs):
            status += localize_block(RangeTable.from_epochs(epochs[i:i + sizes[k % len(sizes)]]), loc)["status"]
            i, k = i + sizes[k % len(sizes)], k + 1
        return (None if loc.swap.result is None else loc.swap.result.calibrated), status

    one = cut([1])
    assert one[0] is True
    rng = random.Random(2)
    for sizes in ([len(epochs)], [4096], [rng.randint(1, 120) for _ in range(len(epochs))]):
        assert cut(sizes) == one, sizes[:3]
    # bench's whole table: the same notion, from the row the preparer found (A3 first ranges at row 450)
    from uwbcli.localize.ranges import prepare_ranges

    whole = RangeTable.from_epochs(epochs)
    over = prepare_ranges(whole, site, table).calibrated_over
    assert [over(n) for n in (0, 1, 400, 450, 451, len(epochs))] == [True] * 4 + [False] * 2
    full = prepare_ranges(whole, site, read_calibration(str(sim / "errors.json"))).calibrated_over
    assert full(len(epochs)) and not prepare_ranges(whole, site).calibrated_over(1)
