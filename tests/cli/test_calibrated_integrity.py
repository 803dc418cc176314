"""The integrity test on calibrated ranges (integrity.py ``test_sigma``, ``zero_bias``): with a calibration table
applied to every channel the test's sigma is the noise and what the table left (0.11 m), not the floor (0.25 m)
that an uncalibrated log's channel biases need, and ILS-C's common bias is tested against zero. On `uwb simulate`
walks localized with their own (perfect) table through the installed `uwb bench`."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from tests.conftest import run_uwb

MODEL_FREE = "ils,ils-c,ds,dsrm"
FILTERS = "ekf,ekf-c,ckf-c,ekf-ec"


def bench(tmp: Path, *simulate: str, algo: str = MODEL_FREE, seed: int = 1,
          options: tuple[str, ...] = ()) -> dict[str, dict]:
    """Each method's (``algo``: the model-free ones) bench figures on the walk `uwb simulate --seed seed
    *simulate` writes into tmp, localized with the walk's own calibration table (errors.json: the channels' true
    biases and scale errors) and bench's ``options``."""
    done = run_uwb("simulate", "-d", tmp, "--log-format", "csv", "--seed", str(seed), *simulate)
    assert done.returncode == 0, done.stderr.decode()
    out = tmp / "bench.json"
    done = run_uwb("bench", tmp / "walk.csv", "--site", tmp / "site.json", "--truth", tmp / "truth.csv",
                   "--calibration", tmp / "errors.json", "--algo", algo, "--repeat", "1", "-q", "--json", out,
                   *options)
    assert done.returncode in (0, 3), done.stderr.decode()
    return {m["name"]: m for m in json.loads(out.read_text())["methods"]}


def test_four_corners_nlos_is_not_ok_metres_off(tmp_path):
    """Four corners, 25 % NLOS, calibrated: at the floor's 0.25 m the NLOS ranges passed, ok fixes 1.6-1.9 m off
    and 17-30 % of them beyond 3 of their sigmas; at 0.11 m, 0.6-0.8 m and 8-12 %."""
    methods = bench(tmp_path, "--anchors", "4", "--layout", "corners", "--nlos-rate", "0.25")
    for name, m in methods.items():
        assert m["max_ok_error_m"] < 1.2, name
        assert m["sigma_beyond3_share"] < 0.15, name
        assert m["ok_fixes"] > 300, name  # 325-369 of 600 (one range in four NLOS: 32 % of epochs clean)


def test_three_anchors_nlos_common_bias_is_tested(tmp_path):
    """The paper's three anchors, 20 % NLOS, calibrated: ILS-C has no spare range (3 unknowns), so only its
    common bias (zero on calibrated ranges) can show a fault: 28 % of its ok fixes were beyond 3 sigma (30 > 1 m
    off), 8.5 % now; the other methods 13-21 % -> 7-8 %."""
    methods = bench(tmp_path, "--anchors", "3", "--nlos-rate", "0.2")
    for name, m in methods.items():
        assert m["sigma_beyond3_share"] < 0.11, name


def test_three_anchors_nlos_is_held_to_the_protection_limit(tmp_path):
    """The paper's three anchors, 20 % NLOS (seed 2), calibrated: a 3-range fix is held to a protection level
    (raim.verified; ILS-C's through its zero-bias test). At the default limit (2 m) the ok fixes > 1 m off
    5/4/1/5 -> 0/1/0/1 (ils, ils-c, ds, dsrm), the worst 2.04/1.81/1.95/1.90 -> 0.74/1.04/0.79/1.03 m, the share
    beyond 3 sigma (bench's, per axis) 10.4/9.5/5.7/9.6 % -> 7.2/7.7/3.1/6.7 %; at ``--protection-limit 1``
    (which did not reach them before) -> 4.1/5.4/1.3/4.0 %."""
    walk = ("--anchors", "3", "--nlos-rate", "0.2")
    default = bench(tmp_path / "default", *walk, seed=2)
    tight = bench(tmp_path / "tight", *walk, seed=2, options=("--protection-limit", "1"))
    for name in MODEL_FREE.split(","):
        assert default[name]["max_ok_error_m"] < 1.1, name
        assert default[name]["sigma_beyond3_share"] < 0.08, name
        assert tight[name]["sigma_beyond3_share"] < 0.056, name
        assert tight[name]["ok_fixes"] > 130, name  # 149-186 of 600 (259-368 before, any limit)


def test_three_anchors_sigma_carries_the_fault_one_spare_range_cannot_see(tmp_path):
    """The paper's three anchors, 20 % NLOS (seed 2), calibrated: a 0.3-0.6 m NLOS excess passes a test with one
    spare range and moves the fix 0.4-0.7 m, so bench's share beyond 3 sigma (per axis) was 7.2/7.7/3.1/6.7 %
    (ils, ils-c, ds, dsrm) at a sigma of 0.14 m; with the fault the test cannot tell from the noise in the sigma
    (raim.add_fault_term) 0 %, the ok fixes and their errors as they were (221/233/193/223, worst 0.74-1.04 m)."""
    methods = bench(tmp_path, "--anchors", "3", "--nlos-rate", "0.2", seed=2)
    for name, m in methods.items():
        assert m["sigma_beyond3_share"] < 0.01, name
        assert m["ok_fixes"] > 180, name
        assert m["max_ok_error_m"] < 1.1, name


def test_eight_anchors_nlos_excluded_fix_keeps_the_residual_protection_level(tmp_path):
    """Eight anchors on a circle, 30 % NLOS (seed 4), calibrated: an ILS-C fix that excluded a range is held to
    the residual test's protection level; the smaller of it and the zero-bias test's (the 3-range bound) made
    7 more fixes ok, the worst ok 0.61 -> 1.53 m off."""
    methods = bench(tmp_path, "--anchors", "8", "--layout", "circle", "--nlos-rate", "0.3", algo="ils-c", seed=4)
    assert methods["ils-c"]["max_ok_error_m"] < 1.0
    assert methods["ils-c"]["ok_fixes"] >= 440  # 450


def test_clean_calibrated_walks_keep_their_ok_fixes(tmp_path):
    """Clean walks, calibrated: the tighter test keeps ILS, ILS-C and DSRM's ok fixes on four corners (600 of
    600) and DS's within 8 % (the ones it lost were up to 0.78 m off, on 0.1 m noise). On three anchors, whose
    mirror test keeps its 1 m ambiguity distance (0.5 m there made 9 % of ILS's fixes suspect), the protection
    level a 3-range fix is held to since the fourteenth round keeps 62 % of ILS, ILS-C and DSRM's ok fixes
    (300-313 of 485-490) and 70 % of DS's (277 of 395): the others lie where one range's fault could move the fix
    more than 2 m unseen (near the line of two anchors)."""
    for folder, layout, ok in (("corners", ["--anchors", "4", "--layout", "corners"], (594, 594, 594, 550)),
                               ("three", ["--anchors", "3"], (295, 308, 297, 272))):
        methods = bench(tmp_path / folder, *layout)
        for name, least in zip(("ils", "ils-c", "dsrm", "ds"), ok):
            assert methods[name]["ok_fixes"] >= least, (folder, name)
            assert methods[name]["max_ok_error_m"] < 0.5, (folder, name)


def test_filters_test_calibrated_ranges_at_the_calibrated_sigma(tmp_path):
    """The filters on calibrated ranges (ekf.tested): four corners, A1 blocked (NLOS at every epoch), ekf-c and
    ckf-c had 135 ok fixes, every one beyond 3 of its sigmas (7 > 1 m: the running centre had learnt A1's bias);
    now none is ok (one range excluded of four leaves no spare one to vouch for the fix); ekf-ec, whose A1 bias
    state absorbs the excess, neither (epochs.table_biases). 25 % NLOS: 15-21 % of the ok fixes beyond 3 sigma
    (bench), now 3-4 %; a clean walk keeps its 597 ok fixes."""
    blocked = bench(tmp_path / "blocked", "--anchors", "4", "--layout", "corners", "--blocked", "A1", algo=FILTERS)
    nlos = bench(tmp_path / "nlos", "--anchors", "4", "--layout", "corners", "--nlos-rate", "0.25", algo=FILTERS)
    clean = bench(tmp_path / "clean", "--anchors", "4", "--layout", "corners", algo=FILTERS)
    for name in FILTERS.split(","):
        assert blocked[name]["ok_fixes"] < 10, name  # ekf-ec: 124 before table_biases, 19 of them beyond 3 sigma
        assert nlos[name]["sigma_beyond3_share"] < 0.06, name  # bench: 2.7-4.2 % (15-21 % before)
        assert nlos[name]["ok_fixes"] > 250, name  # 287-309 of 600 (407-418 before)
        assert clean[name]["ok_fixes"] >= 597, name


def ekf_ec_track(tmp: Path, table: Path, *options: str) -> tuple[list[dict[str, str]], np.ndarray, np.ndarray]:
    """ekf-ec's track of the walk in tmp (`uwb localize`, calibrated with ``table``, and ``options``): its rows,
    each row's error against truth.csv and its sigma hypot(sx, sy)."""
    out = tmp / "track.csv"
    done = run_uwb("localize", tmp / "walk.csv", "--site", tmp / "site.json", "--calibration", table,
                   "--algo", "ekf-ec", "-o", out, *options)
    assert done.returncode == 0, done.stderr.decode()
    truth = np.genfromtxt(tmp / "truth.csv", delimiter=",", names=True)
    rows = list(csv.DictReader(out.open()))
    t = np.array([float(r["t"]) for r in rows])
    error = np.hypot(np.array([float(r["x"] or "nan") for r in rows]) - np.interp(t, truth["t"], truth["x"]),
                     np.array([float(r["y"] or "nan") for r in rows]) - np.interp(t, truth["t"], truth["y"]))
    return rows, error, np.hypot([float(r["sx"] or "nan") for r in rows], [float(r["sy"] or "nan") for r in rows])


def test_ekf_ec_bias_state_beyond_the_table_is_not_ok(tmp_path):
    """epochs.table_biases: four corners, A1 blocked (NLOS at every epoch), calibrated with the walk's own table.
    ekf-ec's A1 bias state absorbed the excess (0.9-1.5 m) and 19 of its 124 ok fixes were beyond 3 sigma (up to
    0.6 m off); the bias state beyond what the table allows (3.3 sigma of hypot(0.05, 0.1) m) makes them suspect,
    at most 2 % of the ok ones beyond 3 sigma (the other filters' share on the calibrated sweep), and the filter
    does not restart for it: one start, its rows suspect, not reinitialised."""
    done = run_uwb("simulate", "-d", tmp_path, "--log-format", "csv", "--seed", "1", "--anchors", "4", "--layout",
                   "corners", "--blocked", "A1")
    assert done.returncode == 0, done.stderr.decode()
    rows, error, sigma = ekf_ec_track(tmp_path, tmp_path / "errors.json")
    ok = np.array([r["status"] == "ok" for r in rows])
    assert np.sum(ok & (error > 3 * sigma)) <= 0.02 * ok.sum()  # 19 of 124 before
    assert sum(r["status"] == "reinitialised" for r in rows) == 0
    assert sum(r["status"] == "suspect" for r in rows) > 100  # 139: the track goes on, suspect


def test_ekf_ec_table_off_by_a_session_drift_keeps_the_run(tmp_path):
    """A table from another session (LIAS: lias-static's on the dynamic logs leaves ekf-ec's bias states up to
    0.26 m): the clean four-corner walk with A1's bias in its table 0.2 m off keeps ekf-ec's ok fixes and does not
    restart (a zero-bias test at the table's 0.05 m failed such states and restarted the filter; with
    calibration_drift_m = 0, suspect without a restart: 192 of 600 ok)."""
    done = run_uwb("simulate", "-d", tmp_path, "--log-format", "csv", "--seed", "1", "--anchors", "4", "--layout",
                   "corners")
    assert done.returncode == 0, done.stderr.decode()
    table = json.loads((tmp_path / "errors.json").read_text())
    for channel in table["channels"]:
        if channel["anchor"] == "A1":
            channel["bias_m"] += 0.2
    drifted = tmp_path / "drifted.json"
    drifted.write_text(json.dumps(table))
    rows, error, sigma = ekf_ec_track(tmp_path, drifted)
    ok = np.array([r["status"] == "ok" for r in rows])
    assert ok.sum() >= 590  # of 600 (597 with the walk's own table)
    assert sum(r["status"] == "reinitialised" for r in rows) == 0
    assert np.sum(ok & (error > 3 * sigma)) <= 0.02 * ok.sum()
    # --calibration-drift (IntegrityLimits.calibration_drift_m, no option before): 0 for a table of the log's own
    # session tests the states at the table's 0.05 m, and A1's 0.2 m is then beyond it
    rows, _, _ = ekf_ec_track(tmp_path, drifted, "--calibration-drift", "0")
    assert sum(r["status"] == "ok" for r in rows) < 300  # 192
    assert sum(r["status"] == "reinitialised" for r in rows) == 0
    done = run_uwb("localize", tmp_path / "walk.csv", "--site", tmp_path / "site.json", "--algo", "ekf-ec",
                   "--calibration", drifted, "--calibration-drift", "-1")
    assert done.returncode == 2 and b"--calibration-drift" in done.stderr, done.stderr.decode()


def test_streamed_localize_tests_at_the_calibrated_sigma(tmp_path):
    """`uwb localize` (the streamed path: its estimators are built per tag as the chunks come) tests as bench
    does: the 25 % NLOS walk's ils-c track, calibrated, had ok fixes 1.69 m off; now 0.70 m."""
    done = run_uwb("simulate", "-d", tmp_path, "--log-format", "csv", "--seed", "1", "--anchors", "4", "--layout",
                   "corners", "--nlos-rate", "0.25")
    assert done.returncode == 0, done.stderr.decode()
    out = tmp_path / "track.csv"
    done = run_uwb("localize", tmp_path / "walk.csv", "--site", tmp_path / "site.json", "--calibration",
                   tmp_path / "errors.json", "--algo", "ils-c", "-o", out)
    assert done.returncode == 0, done.stderr.decode()
    truth = np.genfromtxt(tmp_path / "truth.csv", delimiter=",", names=True)
    rows = list(csv.DictReader(out.open()))
    ok = [r for r in rows if r["status"] == "ok"]
    t = np.array([float(r["t"]) for r in ok])
    error = np.hypot(np.array([float(r["x"]) for r in ok]) - np.interp(t, truth["t"], truth["x"]),
                     np.array([float(r["y"]) for r in ok]) - np.interp(t, truth["t"], truth["y"]))
    assert 300 < len(ok) < 450  # 369 of 600 (518 before)
    assert error.max() < 1.0


def test_the_test_sigma_follows_the_table_not_how_the_log_is_cut(tmp_path):
    """Which test a tag gets is known from the table and the site before any range (RangePreparer.covers): a
    table that lacks one channel, ranging first at row 200, gives the floor's test from the first row on, the
    same in one block, one epoch a block, random cuts and the whole-table path (it read "calibrated" on a live
    run's first blocks and not on a file's first chunk, and the statuses followed the cut; the channel term's
    calibration is each row's own, for the same reason); a tag the table has
    every channel of keeps the calibrated test beside one it lacks (several tags, one memoryless estimator)."""
    import random

    from uwbcli.io.calibration_file import read_calibration
    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.site import read_site
    from uwbcli.localize import Localizer, prepare_ranges, run_method
    from uwbcli.localize.localizer import localize_block
    from uwbcli.model import RangeTable

    done = run_uwb("simulate", "-d", tmp_path, "--log-format", "csv", "--seed", "1", "--anchors", "4", "--layout",
                   "corners", "--nlos-rate", "0.25", "--tags", "2", "--duration", "30")
    assert done.returncode == 0, done.stderr.decode()
    with (tmp_path / "walk.csv").open() as f:
        rows = list(csv.reader(f))
    a3 = rows[0].index("A3")
    for row in rows[1:201]:
        row[a3] = ""  # A3 silent at first
    with (tmp_path / "late.csv").open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    doc = json.loads((tmp_path / "errors.json").read_text())
    doc["channels"] = [c for c in doc["channels"] if (c["tag"], c["anchor"]) != ("T0", "A3")]
    (tmp_path / "partial.json").write_text(json.dumps(doc))
    site, table = read_site(str(tmp_path / "site.json")), read_calibration(str(tmp_path / "partial.json"))
    epochs = list(read_range_log(str(tmp_path / "late.csv")))
    whole = prepare_ranges(RangeTable.from_epochs(epochs), site, table)
    assert whole.covered == frozenset({"T1"})
    for method in ("ils-c", "ekf-c"):
        track = run_method(whole, method).data
        want = (track["status"], np.asarray(track["sx"]), np.asarray(track["sy"]))

        def cut(sizes: list[int], method: str = method) -> tuple[list[str], np.ndarray, np.ndarray]:
            loc = Localizer(site, method, None, table, history=False)
            out: dict[str, list] = {"status": [], "sx": [], "sy": []}
            i = k = 0
            while i < len(epochs):
                block = localize_block(RangeTable.from_epochs(epochs[i:i + sizes[k % len(sizes)]]), loc)
                for c in out:
                    out[c] += list(block[c])
                i, k = i + sizes[k % len(sizes)], k + 1
            return out["status"], np.asarray(out["sx"]), np.asarray(out["sy"])

        rng = random.Random(5)
        for sizes in ([1], [len(epochs)], [rng.randint(1, 100) for _ in range(len(epochs))]):
            status, sx, sy = cut(sizes)
            assert status == want[0], (method, sizes[:3])
            # the channel term too: a row is calibrated by its own ranges (ranges.uncompensated), not the block's
            np.testing.assert_allclose(sx, want[1], atol=1e-9, err_msg=f"{method} {sizes[:3]}")
            np.testing.assert_allclose(sy, want[2], atol=1e-9, err_msg=f"{method} {sizes[:3]}")
    full = prepare_ranges(RangeTable.from_epochs(epochs), site, read_calibration(str(tmp_path / "errors.json")))
    tags = np.array(whole.tags)
    for tag, same in (("T1", True), ("T0", False)):  # T1 covered either way: its test is the calibrated one
        mine = [s for s, g in zip(run_method(whole, "ils-c").data["status"], tags) if g == tag]
        other = [s for s, g in zip(run_method(full, "ils-c").data["status"], tags) if g == tag]
        assert (mine == other) == same, tag


def test_channel_sigma_is_the_calibrated_test_sigma_and_its_help_says_so(tmp_path):
    """`--channel-sigma B,S`'s B is what a calibration table leaves, so on calibrated ranges it is also in the
    integrity test's sigma (sqrt(range_sigma^2 + B^2)) and the robust loss's scale: `0,0` there tests at the
    range sigma (ils-c on the 25 % NLOS walk, 30 s: 127 -> 133 suspect); uncalibrated it changes only sx, sy.
    Its help said "Positions and statuses do not change" on every run."""
    done = run_uwb("simulate", "-d", tmp_path, "--log-format", "csv", "--seed", "1", "--anchors", "4", "--layout",
                   "corners", "--nlos-rate", "0.25", "--duration", "30")
    assert done.returncode == 0, done.stderr.decode()

    def track(*options: str) -> list[dict[str, str]]:
        out = tmp_path / "track.csv"
        done = run_uwb("localize", tmp_path / "walk.csv", "--site", tmp_path / "site.json", "--algo", "ils-c",
                       "-o", out, *options)
        assert done.returncode == 0, done.stderr.decode()
        return list(csv.DictReader(out.open()))

    def fixes(rows: list[dict[str, str]]) -> list[tuple[str, str, str]]:
        return [(r["x"], r["y"], r["status"]) for r in rows]

    assert fixes(track()) == fixes(track("--channel-sigma", "0,0"))  # uncalibrated: the fixes exactly
    cal = ("--calibration", str(tmp_path / "errors.json"))
    suspect = [sum(r["status"] == "suspect" for r in track(*cal, *more)) for more in ((), ("--channel-sigma", "0,0"))]
    assert suspect[1] > suspect[0]
    for command in ("localize", "bench"):
        done = run_uwb(command, "--help")
        lines = done.stdout.decode().splitlines()
        start = next(i for i, line in enumerate(lines) if line.lstrip().startswith("--channel-sigma"))
        end = next(i for i in range(start + 1, len(lines)) if lines[i].lstrip().startswith("-"))
        option = " ".join(" ".join(lines[start:end]).split())  # the option's own help, rewrapped
        assert "statuses do not change." not in option, command
        assert "integrity test" in option, command


def test_bias_filters_start_on_calibrated_ranges_with_a_blocked_anchor(tmp_path):
    """Five anchors, A1 blocked for the whole walk, calibrated: ekf-c and ckf-c started from ILS-C's fix, whose
    common-bias unknown left one spare range after excluding A1 where RAIM asks two, so they never started (600
    of 600 `waiting_for_fix`, ekf ok 596); a common bias state now starts at 0 from ILS's fix (first_fix.bias_prior):
    596 ok, worst 0.22 m."""
    methods = bench(tmp_path, "--anchors", "5", "--layout", "circle", "--blocked", "A1", algo="ekf,ekf-c,ckf-c")
    for name in ("ekf-c", "ckf-c"):
        assert methods[name]["ok_fixes"] >= 590, name
        assert methods[name]["max_ok_error_m"] < 0.3, name
        assert methods[name]["sigma_beyond3_share"] < 0.01, name
    assert methods["ekf"]["ok_fixes"] >= 590


def test_bias_prior_help_says_what_a_calibrated_common_bias_starts_at():
    """--bias-prior's help said 'default: ILS-C's at the first fix' after a common bias state on calibrated
    ranges started at 0 (first_fix.bias_prior, docs/algorithms.md's table)."""
    done = run_uwb("localize", "--help")
    assert done.returncode == 0
    text = " ".join(done.stdout.decode().split())
    assert "initial bias (default: ILS-C's at the first fix; on calibrated ranges, ekf-c and ckf-c: 0)" in text
