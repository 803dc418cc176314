"""`uwb localize` and `uwb methods`, run as the installed entry point on real files."""

from __future__ import annotations

import io
import json
import subprocess

import numpy as np
import pytest

from tests.conftest import SAMPLES, uwb_executable
from uwbcli.io.mcap_io import iter_mcap_messages
from uwbcli.io.rangelog_write import CsvRangeLogWriter, mcap_range_log_writer
from uwbcli.io.site import write_site
from uwbcli.io.track import read_track
from uwbcli.simulate import Scenario, simulate_walk

NAMES = ["ils", "ds", "dsrm", "ils-c", "ekf", "ekf-ec", "ekf-c", "ckf", "ckf-c"]


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    d = tmp_path_factory.mktemp("walk")
    sim = simulate_walk(Scenario(seed=4, tags=["T0", "T1"], duration_s=10.0, dropout_rate=0.05))
    write_site(sim.site, str(d / "site.json"))
    with open(d / "walk.csv", "w", newline="") as f:
        w = CsvRangeLogWriter(f, list(sim.site.anchors), with_point=False)
        for e in sim.epochs:
            w.write(e)
    with open(d / "walk.mcap", "wb") as f, mcap_range_log_writer(f) as w:
        for e in sim.epochs:
            w.write(e)
    return d, sim


def _rmse(track, sim):
    e2 = (track.data["x"] - sim.truth_xyz[:, 0]) ** 2 + (track.data["y"] - sim.truth_xyz[:, 1]) ** 2
    return float(np.sqrt(np.nanmean(e2)))


@pytest.mark.parametrize("name", NAMES)
def test_every_method_csv(uwb, walk, tmp_path, name):
    d, sim = walk
    out = tmp_path / "track.csv"
    r = uwb("localize", d / "walk.mcap", "--site", d / "site.json", "--algo", name, "-o", out)
    assert r.returncode == 0, r.stderr
    assert r.stdout == b""
    assert f"localize {name}: {len(sim.epochs)} epochs, 2 tag(s)".encode() in r.stderr
    track = read_track(str(out))
    assert len(track) == len(sim.epochs) and track.columns[:4] == ["t", "tag", "x", "y"]
    assert track.columns[-1] == "status"
    assert _rmse(track, sim) < 1.7  # uncalibrated; the accuracy itself is tested in tests/algorithms


def test_stdin_to_stdout_matches_file(uwb, walk):
    d, _ = walk
    piped = uwb("localize", "-", "--site", d / "site.json", "--algo", "ekf-c", input=(d / "walk.mcap").read_bytes())
    direct = uwb("localize", d / "walk.csv", "--site", d / "site.json", "--algo", "ekf-c")
    assert piped.returncode == 0 and direct.returncode == 0, piped.stderr
    assert piped.stdout == direct.stdout
    assert piped.stdout.startswith(b"t,tag,x,y,vx,vy,bias,sx,sy,status\n")


def test_mcap_output_on_a_pipe(uwb, walk):
    d, sim = walk
    r = uwb("localize", d / "walk.csv", "--site", d / "site.json", "--algo", "ckf", "-o", "-", "--format", "mcap")
    assert r.returncode == 0, r.stderr
    msgs = list(iter_mcap_messages(io.BytesIO(r.stdout), "stdout"))
    topics = [m.topic for m in msgs]
    assert topics[0] == "/uwb/anchors" and topics.count("/uwb/track") == len(sim.epochs)
    assert topics.count("/uwb/pose/T0") > 0
    # the whole file: summary, footer and magic (mcap's own buffer over a pipe was once never flushed at the end)
    from mcap.reader import make_reader

    assert r.stdout.endswith(b"\x89MCAP0\r\n")
    reader = make_reader(io.BytesIO(r.stdout), validate_crcs=True)
    summary = reader.get_summary()
    assert summary is not None and summary.statistics.message_count == len(msgs)
    assert sum(1 for _ in reader.iter_messages()) == len(msgs)


def test_live_rows_come_out_before_the_input_ends(walk):
    """Behind `uwb record -o -`: a row per epoch appears while stdin is still open."""
    d, _ = walk
    lines = (d / "walk.csv").read_text().splitlines(keepends=True)
    proc = subprocess.Popen([uwb_executable(), "localize", "-", "--site", str(d / "site.json"), "--algo", "ekf"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        proc.stdin.write("".join(lines[:6]).encode())
        proc.stdin.flush()
        got = [proc.stdout.readline() for _ in range(3)]  # header + 2 rows, stdin still open
        assert got[0].startswith(b"t,tag,x,y")
        assert got[1].count(b",") == 8
    finally:
        proc.stdin.close()
        proc.wait(timeout=30)


def test_unknown_algo_is_a_usage_error(uwb, walk):
    d, _ = walk
    r = uwb("localize", d / "walk.csv", "--site", d / "site.json", "--algo", "kalman")
    assert r.returncode == 2
    assert b"'ckf-c'" in r.stderr


def test_unknown_anchor_is_one_line_exit_1(uwb, walk, tmp_path):
    d, _ = walk
    log = tmp_path / "bad.csv"
    log.write_text("t,tag,A0,A1,A2,A9\n0.0,T0,1,2,3,4\n")
    r = uwb("localize", log, "--site", d / "site.json", "--algo", "ils")
    assert r.returncode == 1
    assert r.stderr.decode().strip().count("\n") == 0 and "anchor(s) A9 that the site" in r.stderr.decode()


def test_calibration_warns_once_listing_the_missing_channels(uwb, walk, tmp_path):
    d, sim = walk
    cal = tmp_path / "cal.json"
    cal.write_text('{"format": "uwb-calibration/1", "channels": ['
                   '{"tag": "T0", "anchor": "A0", "scale_factor_error": 0.00744, "bias_m": 0.25933},'
                   '{"tag": "T0", "anchor": "A1", "scale_factor_error": 0.00829, "bias_m": 0.39504},'
                   '{"tag": "T0", "anchor": "A2", "scale_factor_error": 0.05141, "bias_m": 0.57882}]}')
    for log in ("walk.csv", "-"):
        r = uwb("localize", d / log if log != "-" else "-", "--site", d / "site.json", "--algo", "dsrm",
                "--calibration", cal, input=(d / "walk.csv").read_bytes() if log == "-" else None)
        assert r.returncode == 0, r.stderr
        err = r.stderr.decode()
        assert err.count("warning") == 1 and err.count("no channels T1-A0, T1-A1, T1-A2 (3): their ranges") == 1


def test_3d_site_needs_a_tag_height(uwb, tmp_path):
    doc = json.loads((SAMPLES / "lias" / "site.json").read_text())
    del doc["tag_height"]
    site = tmp_path / "site.json"
    site.write_text(json.dumps(doc))
    log = tmp_path / "one.csv"
    log.write_text("t,tag,A0,A1,A2\n0.0,T0,4.59,1.58,3.21\n")
    r = uwb("localize", log, "--site", site, "--algo", "ils")
    assert r.returncode == 1 and b"tag height" in r.stderr


@pytest.mark.parametrize("name,bound", [("dsrm", 0.16), ("ekf-c", 0.12)])
def test_real_data_lias(uwb, tmp_path, name, bound):
    """LIAS-CUHKSZ dynamic "fast" clip shipped in samples/lias (20 s, 3 tags, 8 anchors at z~1.04 m, tags at
    ~0.97 m, motion-capture truth). Measured: dsrm 0.135 m, ekf-c 0.096 m RMSE (uncalibrated); on the whole
    60 s clip of shared/datasets: dsrm 0.149 m, ekf-c 0.095 m."""
    d = SAMPLES / "lias"
    out = tmp_path / "track.csv"
    r = uwb("localize", d / "dynamic-ranges.csv", "--site", d / "site.json", "--algo", name,
            "--tag-height", "0.97", "-o", out)
    assert r.returncode == 0, r.stderr
    track = read_track(str(out))
    truth = np.loadtxt(d / "dynamic-truth.csv", delimiter=",", skiprows=1, usecols=(2, 3))
    err = np.hypot(track.data["x"] - truth[:, 0], track.data["y"] - truth[:, 1])
    assert np.sqrt(np.mean(err ** 2)) < bound


def test_methods_table(uwb):
    r = uwb("methods")
    assert r.returncode == 0
    text = r.stdout.decode()
    for name in NAMES:
        assert f"\n{name} " in text
    assert "Eq. 31" in text and "bias_<anchor>" in text and "accel_psd" in text


def test_output_that_is_a_directory_and_a_tag_height_on_a_2d_site(uwb, tmp_path):
    sim = SAMPLES / "sim"
    r = uwb("localize", sim / "walk.csv", "--site", sim / "site.json", "--algo", "ils", "-o", tmp_path)
    assert r.returncode == 1
    assert r.stderr.decode().strip() == f"uwb: error: {tmp_path}: is a directory; give a file name"
    r = uwb("localize", sim / "walk.csv", "--site", sim / "site.json", "--algo", "ils", "--tag-height", "1")
    assert r.returncode == 1 and b"--tag-height: a tag height needs anchors with z" in r.stderr
    assert b"Traceback" not in r.stderr


@pytest.mark.parametrize("log", ["", "t,tag,A0,A1,A2\n", "t,tag,A0,A1,A9\n1.0,T0,3.4,7.8,7.8\n"])
def test_a_log_that_fails_before_its_first_row_writes_nothing_to_stdout(uwb, tmp_path, log):
    """An empty log, one without rows, or one ranging to an anchor the site lacks: exit 1 as before, and stdout
    empty, as `-o FILE` is left unwritten (before, stdout got the track's header: `> track.csv` made a header-only
    track next to the error). A good log's output is unchanged, header first."""
    bad = tmp_path / "bad.csv"
    bad.write_text(log)
    site = SAMPLES / "sim" / "site.json"
    done = uwb("localize", bad, "--site", site, "--algo", "ils")
    assert done.returncode == 1 and done.stdout == b"", done.stdout
    good = uwb("localize", SAMPLES / "sim" / "walk.csv", "--site", site, "--algo", "ils")
    assert good.returncode == 0 and good.stdout.startswith(b"t,tag,x,y,rejected,sx,sy,status\n1765584000.000691,")


@pytest.mark.parametrize("method, unused", [
    ("ils", ["--accel-psd", "--bias-walk", "--gate"]),
    ("ekf", ["--bias-walk"]),
    ("selfcal", ["--bias-walk", "--gate"]),
    ("ekf-c", []),
])
def test_a_tuning_option_the_method_does_not_use_is_warned(uwb, method, unused):
    """`--accel-psd 3` with ils (or `--bias-walk` with ekf, `--gate` with selfcal) changed nothing, byte for byte,
    and said nothing; --robust on a filter was already warned. Each unused option given is now one warning, and the
    track is still what the method gives without it."""
    args = ["localize", SAMPLES / "sim" / "walk.csv", "--site", SAMPLES / "sim" / "site.json", "--algo", method]
    done = uwb(*args, "--accel-psd", "3", "--gate", "2", "--bias-walk", "0.1")
    assert done.returncode == 0, done.stderr
    warned = [ln.split(":")[2].strip() for ln in done.stderr.decode().splitlines() if "does not use it" in ln]
    assert warned == unused
    if unused == ["--accel-psd", "--bias-walk", "--gate"]:  # every option unused: the same track
        assert done.stdout == uwb(*args).stdout


@pytest.mark.parametrize("fmt", ["tum", "ros2", "ros1"])
def test_a_ros_or_tum_format_into_a_folder_is_a_usage_error(uwb, tmp_path, fmt):
    """`uwb localize a.mcap b.mcap --format tum -o tracks/` wrote CSV tracks named tracks/a.tum (a `t,tag,x,y`
    header, 601 lines: no TUM reader or evo takes it), `--format ros2` CSV named .ros2, exit 0. The folder form
    writes csv or mcap; the others are one log's (-o FILE), a usage error now, nothing written."""
    sim = SAMPLES / "sim"
    out = tmp_path / "tracks"
    done = uwb("localize", sim / "walk.mcap", sim / "calibration" / "calibration.mcap", "--site", sim / "site.json",
               "--algo", "ils", "--format", fmt, "-o", f"{out}/")
    assert done.returncode == 2, done.stderr
    assert f"--format {fmt} writes one log's track (-o FILE)".encode() in done.stderr
    assert not out.exists() or not any(out.iterdir())


def test_solve_z_on_a_2d_site_says_the_site_is_2d(uwb):
    """`--solve-z` on the simulated (2D) site said `their z spread 0.00 m (below 0.3 m: coplanar anchors ...)`, as
    if the anchors had heights that happened to be equal."""
    sim = SAMPLES / "sim"
    done = uwb("localize", sim / "walk.csv", "--site", sim / "site.json", "--algo", "ils", "--solve-z")
    assert done.returncode == 1 and done.stdout == b""
    assert done.stderr.decode() == "uwb: error: --solve-z: needs anchors with z (the site's anchors are 2D)\n"


def test_a_missing_algo_lists_the_methods_on_one_readable_line(uwb):
    """click lists a missing choice option's values one a line; made one line they read as literal "\\n\\t"
    ("Choose from:\\n\\tils,\\n\\tds, ..."): the list is now on the line."""
    done = uwb("localize", SAMPLES / "sim" / "walk.csv", "--site", SAMPLES / "sim" / "site.json")
    assert done.returncode == 2
    last = done.stderr.decode().splitlines()[-1]
    assert last.startswith("Error: Missing option '--algo'. Choose from: ils, ds, dsrm, ils-c, ekf,"), last
    assert "\\n" not in last and "\\t" not in last
