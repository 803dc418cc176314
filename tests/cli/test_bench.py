"""`uwb bench` through the installed entry point, on the shipped samples and the real LIAS-CUHKSZ clip."""

import json

import numpy as np
import pytest

from tests.conftest import DATASETS, SAMPLES

SIM = SAMPLES / "sim"
LIAS = DATASETS / "lias-dynamic-fast"

REPORT_KEYS = ["format", "log", "site", "calibration", "tag_height", "epochs", "tags", "anchors", "truth",
               "scoring", "timing", "crlb", "ranking", "methods", "metadata"]  # metadata: issue 15 (added last)
TRUTH_KEYS = ["kind", "source", "matched", "epochs", "tolerance_s"]
METHOD_KEYS = ["name", "family", "epochs", "fix_share", "rmse_m", "mean_m", "median_m", "std_m", "p95_m", "max_m",
               "cep50_m", "cep95_m", "time_per_epoch_us", "crlb_rmse_m", "pcrlb_rmse_m", "crlb_undefined", "ok_fixes",
               "suspect_fixes", "other_fixes", "max_ok_error_m", "crlb_model", "statuses"]
FAST = ["--repeat", "1"]


def sim_args(*extra):
    return [str(SIM / "walk.csv"), "--site", str(SIM / "site.json"), *FAST, *extra]


def test_json_report_keys_are_stable(uwb, tmp_path):
    out, md = tmp_path / "r.json", tmp_path / "r.md"
    p = uwb("bench", *sim_args("--truth", str(SIM / "truth.csv"), "--algo", "ils,dsrm,ekf-c",
                               "--json", str(out), "--markdown", str(md)))
    assert p.returncode == 0, p.stderr.decode()
    doc = json.loads(out.read_text())
    assert list(doc) == REPORT_KEYS
    assert doc["format"] == "uwb-bench/1"
    assert list(doc["truth"]) == TRUTH_KEYS
    assert doc["truth"]["kind"] == "trajectory" and doc["truth"]["matched"] == doc["epochs"] == 600
    # then the optional keys: every method has sigma columns (honest sigmas), and the model-free methods are
    # robust by default (issue 13), so their `rejected` count is reported
    assert [list(m) for m in doc["methods"]] == [METHOD_KEYS + ["sigma_beyond3_share", "sigma_ratio_median",
                                                                "rejected"]] * 3
    rmse = [m["rmse_m"] for m in doc["methods"]]
    assert rmse == sorted(rmse) and {m["name"] for m in doc["methods"]} == {"ils", "dsrm", "ekf-c"}
    for m in doc["methods"]:
        assert m["epochs"] == 600 and m["fix_share"] == 1.0
        assert 0 < m["crlb_rmse_m"] < m["rmse_m"]
        assert m["time_per_epoch_us"] > 0
        assert (m["pcrlb_rmse_m"] is None) == (m["family"] != "filter")
    text = md.read_text()
    assert "| method |" in text and "ekf-c" in text
    assert b"RMSE" in p.stdout  # the table goes to stdout when no report takes it


def test_json_to_stdout_moves_the_table_to_stderr(uwb):
    p = uwb("bench", *sim_args("--path", str(SIM / "path.csv"), "--algo", "dsrm", "--json", "-"))
    assert p.returncode == 0, p.stderr.decode()
    doc = json.loads(p.stdout)
    assert doc["truth"]["kind"] == "path" and doc["truth"]["tolerance_s"] is None
    assert b"RMSE" in p.stderr


def test_reference_points_of_a_calibration_session(uwb):
    p = uwb("bench", str(SIM / "calibration" / "calibration.csv"), "--site", str(SIM / "site.json"), *FAST,
            "--algo", "ils", "--json", "-")
    assert p.returncode == 0, p.stderr.decode()
    doc = json.loads(p.stdout)
    assert doc["truth"]["kind"] == "points" and doc["truth"]["matched"] > 0


def test_calibration_table_is_applied(uwb, tmp_path):
    cal = tmp_path / "cal.json"
    p = uwb("calibrate", str(SIM / "calibration" / "calibration.csv"), "--site", str(SIM / "site.json"),
            "-o", str(cal))
    assert p.returncode == 0, p.stderr.decode()
    raw = uwb("bench", *sim_args("--truth", str(SIM / "truth.csv"), "--algo", "ils", "--json", "-"))
    calibrated = uwb("bench", *sim_args("--truth", str(SIM / "truth.csv"), "--algo", "ils", "--json", "-",
                                        "--calibration", str(cal)))
    assert calibrated.returncode == 0, calibrated.stderr.decode()
    before = json.loads(raw.stdout)["methods"][0]["rmse_m"]
    after = json.loads(calibrated.stdout)
    assert after["calibration"] == str(cal)
    assert after["methods"][0]["rmse_m"] < 0.5 * before  # Table 1 biases of 0.26-0.58 m removed


def test_fail_above_exits_3_and_names_the_method(uwb):
    p = uwb("bench", *sim_args("--truth", str(SIM / "truth.csv"), "--algo", "ils,ekf-c", "--fail-above",
                               "rmse_m=0.01", "--fail-above", "p95_m=100"))
    assert p.returncode == 3
    assert b"fail-above: ils: rmse_m" in p.stderr and b"p95_m" not in p.stderr.split(b"fail-above")[-1]
    ok = uwb("bench", *sim_args("--truth", str(SIM / "truth.csv"), "--algo", "ils", "--fail-above", "rmse_m=100"))
    assert ok.returncode == 0


@pytest.mark.parametrize("args, message", [
    (["--fail-above", "rmse=0.5"], b"unknown metric 'rmse'"),
    (["--fail-above", "rmse_m"], b"METRIC=VALUE"),
    (["--algo", "ils,foo"], b"unknown method 'foo'"),
    (["--json", "-", "--markdown", "-"], b"both write to stdout"),
])
def test_usage_errors_exit_2(uwb, args, message):
    p = uwb("bench", *sim_args("--truth", str(SIM / "truth.csv"), *args))
    assert p.returncode == 2 and message in p.stderr


@pytest.mark.parametrize("args, message", [
    (["--truth", str(SIM / "truth.csv"), "--path", str(SIM / "path.csv")], b"give --truth or --path, not both"),
    (["--path", str(SIM / "path.csv"), "--max-gap", "0.1"], b"--max-gap is the time tolerance of a --truth"),
    (["--max-gap", "0.1"], b"--max-gap is the time tolerance of a --truth"),
])
def test_what_a_log_is_scored_against_is_checked_by_the_job(uwb, args, message):
    """bench_job's checks (the API's too): --max-gap with --path was silently ignored (600 of 600 matched)."""
    p = uwb("bench", *sim_args("--algo", "ils", *args))
    assert p.returncode == 2 and message in p.stderr and not p.stdout


def test_usage_errors_without_log(uwb):
    assert uwb("bench").returncode == 2
    p = uwb("bench", str(SIM / "walk.csv"), "--monte-carlo", "2")
    assert p.returncode == 2 and b"drop LOG" in p.stderr


def test_truth_on_another_clock_is_one_clear_line(uwb, tmp_path):
    truth = tmp_path / "truth.csv"
    truth.write_text("t,x,y\n0,1,1\n1,2,2\n")
    p = uwb("bench", *sim_args("--truth", str(truth), "--algo", "ils", "--max-gap", "0.5"))
    assert p.returncode == 1
    err = p.stderr.decode().strip().splitlines()
    assert err[-1].startswith("uwb: error: ") and "found no truth within 0.5 s of any estimate" in err[-1]
    assert "Traceback" not in p.stderr.decode()


def test_unsorted_duplicate_truth_warns_and_scores(uwb, tmp_path):
    lines = (SIM / "truth.csv").read_text().splitlines()
    rows = lines[1:]
    shuffled = [lines[0]] + rows[1::2] + rows[0::2] + rows[:5]  # out of order, 5 duplicated rows
    truth = tmp_path / "truth.csv"
    truth.write_text("\n".join(shuffled) + "\n")
    p = uwb("bench", *sim_args("--truth", str(truth), "--algo", "dsrm", "--json", "-"))
    assert p.returncode == 0, p.stderr.decode()
    assert b"out of time order; sorted" in p.stderr and b"averaged" in p.stderr
    assert json.loads(p.stdout)["truth"]["matched"] == 600


def test_plots_are_valid_pngs(uwb, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg

    figs = tmp_path / "figs"
    p = uwb("bench", *sim_args("--truth", str(SIM / "truth.csv"), "--algo", "ils,ils-c,ekf-ec,ckf-c",
                               "--plot", str(figs)))
    assert p.returncode == 0, p.stderr.decode()
    names = sorted(f.name for f in figs.iterdir())
    assert names == ["biases.png", "error_cdf.png", "error_time.png", "time_per_epoch.png", "tracks.png"]
    for f in figs.iterdir():
        data = f.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
        img = mpimg.imread(str(f))
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        assert np.ptp(img[..., :3]) > 0.5  # not blank


def test_plot_format_and_dpi(uwb, tmp_path):
    """--plot-format svg / pdf write vector files; --dpi sets a PNG's pixels (the CDF is 7.5 x 4.8 inches)."""
    import matplotlib.image as mpimg

    args = sim_args("--truth", str(SIM / "truth.csv"), "--algo", "ils,ekf-c")
    p = uwb("bench", *args, "--plot", str(tmp_path / "svg"), "--plot-format", "svg")
    assert p.returncode == 0, p.stderr.decode()
    svgs = sorted(f.name for f in (tmp_path / "svg").iterdir())
    assert svgs == ["biases.svg", "error_cdf.svg", "error_time.svg", "time_per_epoch.svg", "tracks.svg"]
    assert all(b"<svg" in f.read_bytes()[:1000] for f in (tmp_path / "svg").iterdir())
    p = uwb("bench", *args, "--plot", str(tmp_path / "pdf"), "--plot-format", "pdf")
    assert p.returncode == 0 and (tmp_path / "pdf" / "tracks.pdf").read_bytes()[:5] == b"%PDF-"
    for dpi in (50, 120):
        p = uwb("bench", *args, "--plot", str(tmp_path / f"d{dpi}"), "--dpi", str(dpi))
        assert p.returncode == 0, p.stderr.decode()
        assert mpimg.imread(str(tmp_path / f"d{dpi}" / "error_cdf.png")).shape[:2] == (round(4.8 * dpi), 7.5 * dpi)


def test_monte_carlo_on_the_simulated_scenario(uwb):
    p = uwb("bench", "--monte-carlo", "2", "--duration", "10", "--algo", "ils,ekf-c", *FAST, "--json", "-")
    assert p.returncode == 0, p.stderr.decode()
    doc = json.loads(p.stdout)
    assert doc["format"] == "uwb-bench-monte-carlo/1" and doc["runs"] == 2 and doc["seeds"] == [0, 1]
    m = doc["methods"][0]
    assert list(m["rmse_m"]) == ["mean", "std", "min", "max"]
    assert m["rmse_m"]["min"] <= m["rmse_m"]["mean"] <= m["rmse_m"]["max"]


def test_one_simulated_run(uwb):
    p = uwb("bench", "--simulate", "--duration", "10", "--algo", "ckf-c", *FAST, "--json", "-")
    assert p.returncode == 0, p.stderr.decode()
    doc = json.loads(p.stdout)
    assert doc["format"] == "uwb-bench/1" and doc["truth"]["matched"] == 100


@pytest.mark.skipif(not (LIAS / "ranges.csv").exists(), reason="the LIAS-CUHKSZ clip is not available")
def test_real_lias_clip(uwb, tmp_path):
    # the first ~4 s of the real clip (3 tags, 8 anchors in 3D), scored against its motion-capture truth
    lines = (LIAS / "ranges.csv").read_text().splitlines()
    log = tmp_path / "lias.csv"
    log.write_text("\n".join(lines[:1200]) + "\n")
    p = uwb("bench", str(log), "--site", str(LIAS / "site.json"), "--truth", str(LIAS / "truth.csv"),
            "--tag-height", "0.97", "--algo", "ils,ekf-c", *FAST, "--json", "-")
    assert p.returncode == 0, p.stderr.decode()
    doc = json.loads(p.stdout)
    assert doc["tags"] == ["T0", "T1", "T2"] and doc["tag_height"] == 0.97
    assert doc["truth"]["matched"] == 1199
    by = {m["name"]: m for m in doc["methods"]}
    assert by["ekf-c"]["rmse_m"] < 0.25 and by["ils"]["rmse_m"] < 0.35
    assert by["ekf-c"]["crlb_rmse_m"] < by["ekf-c"]["rmse_m"]


def test_statuses_counted_scored_set_explicit_and_worst_ok_fix_gated(uwb):
    p = uwb("bench", *sim_args("--truth", str(SIM / "truth.csv"), "--algo", "ils,ekf-ec", "--json", "-",
                               "--fail-above", "max_ok_error_m=0.3"))
    assert p.returncode == 3
    assert b"fail-above: ils: max_ok_error_m" in p.stderr
    doc = json.loads(p.stdout)
    assert doc["scoring"]["fixes"] == "ok" and "status ok" in doc["scoring"]["rule"]
    assert "crlb_undefined" in doc["crlb"]["averaging"]
    by = {m["name"]: m for m in doc["methods"]}
    # the uncalibrated 3-anchor walk: some ILS fixes fail their integrity test or do not converge (not ok)
    ils = by["ils"]
    assert ils["ok_fixes"] + ils["suspect_fixes"] + ils["other_fixes"] == 600 == sum(ils["statuses"].values())
    assert ils["statuses"]["ok"] == ils["ok_fixes"] < 600 and ils["statuses"].get("suspect", 0) == ils["suspect_fixes"]
    assert by["ils"]["max_ok_error_m"] == by["ils"]["max_m"]
    assert by["ils"]["crlb_model"] == "snapshot:none" and by["ekf-ec"]["crlb_model"] == "posterior:per_channel"
    assert by["ekf-ec"]["crlb_undefined"] == 0
    every = uwb("bench", *sim_args("--truth", str(SIM / "truth.csv"), "--algo", "ils", "--json", "-",
                                   "--score", "all"))
    assert every.returncode == 0, every.stderr.decode()
    doc_all = json.loads(every.stdout)
    assert doc_all["scoring"]["fixes"] == "all"
    scored_all = doc_all["methods"][0]
    assert scored_all["ok_fixes"] == ils["ok_fixes"]  # the same fixes, scored whatever their status
    assert scored_all["rmse_m"] != ils["rmse_m"]


def test_honest_sigmas_on_a_simulated_walk(uwb):
    # the shipped simulated walk (3 anchors, Table 1's channel errors): with its true errors as the calibration
    # every method's ok fixes stay within their sigmas as honest Gaussian ones do (at most 0.54 % beyond 3
    # sigma, median max(|ex|/sx, |ey|/sy) 0.67-1.05 for the filters; the term is then the calibration's residual,
    # 0.05 m; ILS's below: conservative, fault-free);
    # uncalibrated, the sigmas now carry Table 1's channel errors too (algorithms/channel_sigma.py), and with
    # --channel-sigma 0,0 (the range noise only, as before) most ok fixes are beyond 3 sigma
    names = "ils,ekf,ekf-c,ekf-ec"
    args = sim_args("--truth", str(SIM / "truth.csv"), "--algo", names, "--json", "-")
    raw = uwb("bench", *args)
    noise_only = uwb("bench", *args, "--channel-sigma", "0,0")
    cal = uwb("bench", *args, "--calibration", str(SIM / "errors.json"), "--fail-above", "sigma_beyond3_share=0.0054")
    assert raw.returncode == noise_only.returncode == cal.returncode == 0, (raw.stderr.decode(), cal.stderr.decode())
    now, before, calibrated = ({m["name"]: m for m in json.loads(p.stdout)["methods"]} for p in (raw, noise_only, cal))
    for name in names.split(","):
        assert now[name]["sigma_beyond3_share"] <= 0.01, name
        # ILS's one spare range: its calibrated sigma carries the fault the test cannot tell from the noise
        # (raim.add_fault_term), which this clean walk does not have: 2x the noise's, median 0.85 -> 0.41
        assert (0.35 <= calibrated[name]["sigma_ratio_median"] <= 0.5 if name == "ils"
                else 0.67 <= calibrated[name]["sigma_ratio_median"] <= 1.05), name
        assert now[name]["ok_fixes"] == before[name]["ok_fixes"] and now[name]["rmse_m"] == before[name]["rmse_m"]
    for name in ("ils", "ekf", "ekf-c"):
        assert before[name]["sigma_beyond3_share"] > 0.5 and before[name]["sigma_ratio_median"] > 1.5, name
    assert b"ok >3sig %" in raw.stderr  # the table's column (on stderr: the JSON has stdout)


@pytest.mark.parametrize("layout", [["--anchors", "4", "--layout", "corners", "--seed", "3"],
                                    ["--anchors", "5", "--layout", "circle", "--seed", "4"]])
def test_channel_errors_make_a_fresh_table1_walk_honest(uwb, tmp_path, layout):
    # a walk simulated here (Table 1's channel errors, uncalibrated; seeds the defaults were not chosen on):
    # ils, ekf, ekf-c at most ~1 % of their ok fixes beyond 3 sigma, where the noise-only sigmas leave most
    d = tmp_path / "w"
    assert uwb("simulate", "-d", d, "--log-format", "csv", *layout).returncode == 0
    args = [d / "walk.csv", "--site", d / "site.json", "--truth", d / "truth.csv", "--algo", "ils,ekf,ekf-c",
            "--repeat", "1", "--json", "-"]
    now, before = (uwb("bench", *args, *extra) for extra in ([], ["--channel-sigma", "0,0"]))
    assert now.returncode == before.returncode == 0, now.stderr.decode()
    now_m, before_m = ({m["name"]: m for m in json.loads(p.stdout)["methods"]} for p in (now, before))
    for name in ("ils", "ekf", "ekf-c"):
        assert now_m[name]["sigma_beyond3_share"] <= 0.012 < 0.5 < before_m[name]["sigma_beyond3_share"], name




def test_a_site_that_cannot_fix_a_position_is_warned_and_in_the_report(uwb, tmp_path):
    """Anchors on one line (A2 typed at (20, 0) for (5, 8)): every method has 0 fixes. `uwb localize` warns why;
    bench said nothing (a table of dashes), nor did its markdown report."""
    site = tmp_path / "site.json"
    site.write_text(json.dumps({"anchors": {"A0": [0, 0], "A1": [10, 0], "A2": [20, 0]}}))
    report = tmp_path / "report.md"
    done = uwb("bench", SAMPLES / "sim" / "walk.csv", "--site", site, "--truth", SAMPLES / "sim" / "truth.csv",
               "--algo", "ils,ekf-c", "--repeat", "1", "--markdown", report)
    assert done.returncode == 0, done.stderr
    assert b"uwb: warning: anchors A0, A1, A2 are collinear" in done.stderr
    assert "- anchors A0, A1, A2 are collinear" in report.read_text()


@pytest.mark.parametrize("algo, warned", [("ils,ds", True), ("selfcal", True), ("ils,ekf", False)])
def test_a_gate_no_method_uses_is_warned(uwb, algo, warned):
    """`uwb localize --algo ils --gate 2` warns that ils does not use it; `uwb bench --algo ils,ds --gate 2` gave
    the same numbers as without it and no word. With no filter among the methods it is one warning now."""
    args = ["bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth", SIM / "truth.csv", "--algo", algo]
    done = uwb(*args, "--gate", "2", "--json", "-")
    assert done.returncode == 0, done.stderr
    line = f"uwb: warning: --gate: none of {algo.replace(',', ', ')} is a filter; the results are the same without it"
    assert (line in done.stderr.decode().splitlines()) is warned, done.stderr.decode()
    if algo == "ils,ds":  # and it is so
        plain = json.loads(uwb(*args, "--json", "-").stdout)["methods"]
        gated = json.loads(done.stdout)["methods"]
        for m in (plain, gated):
            for row in m:
                row.pop("time_per_epoch_us", None)
        assert gated == plain


def test_a_shared_site_warning_is_said_once_for_several_logs(uwb, tmp_path):
    """The collinear site's warning is about the one site every log shares: `bench A B` and `localize A B -o DIR/`
    said it once per log (prefixed with each log's name), now once."""
    site = tmp_path / "site.json"
    site.write_text(json.dumps({"anchors": {"A0": [0, 0], "A1": [10, 0], "A2": [20, 0]}}))
    logs = []
    for name in ("a.csv", "b.csv"):
        logs.append(tmp_path / name)
        logs[-1].write_text("t,tag,A0,A1,A2\n0,T,3,8,18\n1,T,3,8,18\n")
    truth = tmp_path / "truth.csv"
    truth.write_text("t,x,y\n0,2,2\n1,2,2\n")
    bench = uwb("bench", *logs, "--site", site, "--truth", truth, "--algo", "ils", "--repeat", "1")
    many = uwb("localize", *logs, "--site", site, "--algo", "ils", "-o", f"{tmp_path / 'out'}/")
    for done in (bench, many):
        assert done.returncode == 0, done.stderr
        assert done.stderr.count(b"are collinear") == 1, done.stderr.decode()


def test_a_logs_time_gaps_are_warned_as_localize_warns_them(uwb):
    """The LIAS static clip's sessions are minutes apart: `uwb localize` warned its 33 gaps longer than 5 s,
    `uwb bench` on the same log said nothing of them (reported by the user review)."""
    lias = SAMPLES / "lias"
    done = uwb("bench", lias / "static-ranges.csv", "--site", lias / "static-site.json", "--algo", "ils",
               "--repeat", "1")
    assert done.returncode == 0, done.stderr
    assert b"uwb: warning: 33 gap(s) longer than 5 s (largest 841.6 s" in done.stderr


def test_a_line_every_log_has_about_itself_still_names_each_log(uwb, tmp_path):
    """Only the site's warnings are said once for several logs: two logs each with the same 10 s gap (the same
    recorder, the same session plan) are two logs with a gap, each named, not one unnamed line that reads as
    the site's or the pooled table's."""
    site = tmp_path / "site.json"
    site.write_text(json.dumps({"anchors": {"A0": [0, 0], "A1": [10, 0], "A2": [5, 8]}}))
    rows = "".join(f"{t},T,2.83,8.54,6.71\n" for t in (0, 1, 2, 12, 13))
    logs = []
    for name in ("a.csv", "b.csv"):
        logs.append(tmp_path / name)
        logs[-1].write_text("t,tag,A0,A1,A2\n" + rows)
    truth = tmp_path / "truth.csv"
    truth.write_text("t,x,y\n" + "".join(f"{t},2,2\n" for t in (0, 1, 2, 12, 13)))
    done = uwb("bench", *logs, "--site", site, "--truth", truth, "--algo", "ils", "--repeat", "1")
    assert done.returncode == 0, done.stderr
    err = done.stderr.decode()
    for log in logs:
        assert f"{log}: 1 gap(s) longer than 5 s" in err, err
    assert err.count("gap(s) longer than 5 s") == 2, err
