"""What made a file: the `uwb` metadata record in MCAPs, the "metadata" key in JSON outputs (and readers that take
files with or without it); `uwb info` on tracks."""

from __future__ import annotations

import hashlib
import io
import json
import subprocess

from tests.conftest import SAMPLES, uwb_executable
from uwbcli.algorithms.epochs import CONFIRM_EPOCHS
from uwbcli.io.mcap_io import McapReadState, iter_mcap_messages

# ekf-c on the sample walk: every fix ok but the first fix's probation (epochs.settle)
STATUSES = f"status {600 - CONFIRM_EPOCHS} ok, {CONFIRM_EPOCHS} suspect"

SIM = SAMPLES / "sim"


def sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_calibration_json_says_what_made_it_and_is_read_back(uwb, tmp_path):
    cal = tmp_path / "cal.json"
    r = uwb("calibrate", SIM / "calibration" / "calibration.mcap", "--site", SIM / "site.json", "-o", cal)
    assert r.returncode == 0, r.stderr
    doc = json.loads(cal.read_text())
    meta = doc["metadata"]
    assert doc["format"] == "uwb-calibration/1" and meta["stage"] == "calibrate"
    assert meta["site"] == {"file": str(SIM / "site.json"), "sha256": sha256(SIM / "site.json")}
    assert meta["uwb_version"] and meta["options"]["robust"] is not None and "output" not in meta["options"]
    assert "command" not in meta  # what decides the numbers, not where the run wrote (--jobs writes the same)
    # the table with its metadata is a calibration like any other; its hash lands in the track's record
    r = uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ekf-c", "--calibration", cal,
            "-o", "-", "--format", "mcap")
    assert r.returncode == 0, r.stderr
    state = McapReadState()
    for _ in iter_mcap_messages(io.BytesIO(r.stdout), "out", state):
        pass
    record = state.metadata["uwb"]
    assert json.loads(record["calibration"])["sha256"] == sha256(cal)
    assert json.loads(record["options"])["method"] == "ekf-c"


def test_site_json_with_metadata_is_read_and_its_metadata_not_copied(uwb, tmp_path):
    r = uwb("simulate", "--out-dir", tmp_path, "--duration", "3")
    assert r.returncode == 0, r.stderr
    site = json.loads((tmp_path / "site.json").read_text())
    assert site["metadata"]["stage"] == "simulate"
    r = uwb("localize", tmp_path / "walk.mcap", "--site", tmp_path / "site.json", "--algo", "ils")
    assert r.returncode == 0, r.stderr
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**site, "metadata": 3}))
    r = uwb("localize", tmp_path / "walk.mcap", "--site", bad, "--algo", "ils")
    assert r.returncode == 0  # metadata is informative: any value is accepted and ignored


def test_bench_and_plan_json_carry_metadata(uwb, tmp_path):
    report = tmp_path / "bench.json"
    r = uwb("bench", SIM / "walk.mcap", "--site", SIM / "site.json", "--truth", SIM / "truth.csv", "--algo",
            "ils,ekf", "--repeat", "1", "--json", report)
    assert r.returncode == 0, r.stderr
    assert json.loads(report.read_text())["metadata"]["options"]["algo"] == "ils,ekf"
    r = uwb("plan", "--site", SIM / "site.json", "--json", "-")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["metadata"]["stage"] == "plan"


def test_info_summarises_a_track(uwb, tmp_path):
    for fmt in ("mcap", "csv"):
        out = tmp_path / f"track.{fmt}"
        r = uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ekf-c", "-o", out)
        assert r.returncode == 0, r.stderr
        r = uwb("info", out)
        assert r.returncode == 0, r.stderr
        first = r.stdout.decode().splitlines()[:2]
        assert first[0].startswith(f"{out}: {fmt} track, 600 rows, 1 tag(s), 59.896 s")
        assert first[1] == f"  tag T0: 600 rows, 600 fixes, 59.896 s; {STATUSES}"
        doc = json.loads(uwb("info", out, "--json").stdout)
        assert doc["track"]["tags"]["T0"]["statuses"] == {"ok": 600 - CONFIRM_EPOCHS, "suspect": CONFIRM_EPOCHS}
    # from stdin (a file, or a pipe: tests/cli/test_info_stdin.py) the same summary, named <stdin>
    with open(tmp_path / "track.mcap", "rb") as stdin:
        piped = subprocess.run([uwb_executable(), "info", "-"], stdin=stdin, capture_output=True, timeout=60)
    assert piped.returncode == 0, piped.stderr
    assert piped.stdout.decode().splitlines()[:2] == ["<stdin>: mcap track, 600 rows, 1 tag(s), 59.896 s; columns "
                                                      "t,tag,x,y,vx,vy,bias,sx,sy,status",
                                                      f"  tag T0: 600 rows, 600 fixes, 59.896 s; {STATUSES}"]


def test_info_on_an_empty_range_log_is_still_a_range_log(uwb, tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("t,tag,A0,A1,A2\n")
    r = uwb("info", empty)
    assert r.returncode == 0, r.stderr
    assert r.stdout.decode().splitlines()[0] == f"{empty}: csv, 0 epochs, 0.000 s"
