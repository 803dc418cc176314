"""`uwb localize --format ros2 | ros1 | tum`: the bags read back with rosbags, TUM files per tag, and evo's APE
on them equal to `uwb bench`'s RMSE."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rosbags")

from tests.conftest import SAMPLES, run_uwb  # noqa: E402
from uwbcli.algorithms.epochs import CONFIRM_EPOCHS  # noqa: E402

OK_ROWS = 600 - CONFIRM_EPOCHS  # ekf-c on the sample walk: every fix ok but the first fix's probation

SIM = SAMPLES / "sim"
LOCALIZE = ("localize", SIM / "walk.mcap", "--site", SIM / "site.json", "--algo", "ekf-c")


def _track_csv(tmp_path: Path) -> list[dict[str, str]]:
    out = run_uwb(*LOCALIZE, "-o", tmp_path / "track.csv")
    assert out.returncode == 0, out.stderr
    with open(tmp_path / "track.csv", newline="") as f:
        return list(csv.DictReader(f))


def _bag_messages(path: Path) -> dict[str, list[tuple[int, str, object]]]:
    from rosbags.highlevel import AnyReader

    found: dict[str, list[tuple[int, str, object]]] = {}
    with AnyReader([path]) as reader:
        for conn, log_time, raw in reader.messages():
            found.setdefault(conn.topic, []).append((log_time, conn.msgtype, reader.deserialize(raw, conn.msgtype)))
    return found


@pytest.mark.parametrize(("fmt", "name"), [("ros2", "track.mcap"), (None, "track.bag")])
def test_bag_holds_poses_path_and_anchors(tmp_path, fmt, name) -> None:
    rows = [row for row in _track_csv(tmp_path) if row["status"] == "ok"]  # the poses are the ok fixes
    args = ["--format", fmt] if fmt else []  # .bag is a ROS 1 bag by its extension
    out = run_uwb(*LOCALIZE, *args, "-o", tmp_path / name)
    assert out.returncode == 0, out.stderr
    data = (tmp_path / name).read_bytes()
    if fmt == "ros2":
        from mcap.reader import make_reader

        with open(tmp_path / name, "rb") as f:
            assert make_reader(f).get_header().profile == "ros2"
    else:
        assert data.startswith(b"#ROSBAG V2.0\n")
    msgs = _bag_messages(tmp_path / name)
    assert sorted(msgs) == ["/uwb/anchors", "/uwb/path/T0", "/uwb/pose/T0"]
    poses = msgs["/uwb/pose/T0"]
    assert {m[1] for m in poses} == {"geometry_msgs/msg/PoseStamped"}
    assert len(poses) == len(rows) == OK_ROWS
    for (log_time, _, pose), row in zip(poses, rows):
        stamp = pose.header.stamp
        assert stamp.sec + stamp.nanosec * 1e-9 == pytest.approx(float(row["t"]), abs=1e-6)
        assert log_time == stamp.sec * 10**9 + stamp.nanosec
        assert pose.header.frame_id == "uwb"
        assert (pose.pose.position.x, pose.pose.position.y) == pytest.approx((float(row["x"]), float(row["y"])),
                                                                              abs=1e-6)
        q = pose.pose.orientation
        assert q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2 == pytest.approx(1.0)
    (_, path_type, path), = msgs["/uwb/path/T0"]
    assert path_type == "nav_msgs/msg/Path" and len(path.poses) == OK_ROWS
    assert path.poses[-1].pose.position.x == poses[-1][2].pose.position.x
    (_, anchors_type, anchors), = msgs["/uwb/anchors"]
    assert anchors_type == "visualization_msgs/msg/MarkerArray"
    site = json.loads((SIM / "site.json").read_text())["anchors"]
    spheres = [m for m in anchors.markers if m.type == 2]
    labels = [m.text for m in anchors.markers if m.type == 9]
    assert labels == list(site)
    assert [(m.pose.position.x, m.pose.position.y) for m in spheres] == [tuple(c[:2]) for c in site.values()]


def test_ros2_to_stdout(tmp_path) -> None:
    out = run_uwb(*LOCALIZE, "--format", "ros2", "-o", "-")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(b"\x89MCAP0\r\n")
    (tmp_path / "piped.mcap").write_bytes(out.stdout)
    assert len(_bag_messages(tmp_path / "piped.mcap")["/uwb/pose/T0"]) == OK_ROWS


def _two_tag_log(tmp_path: Path) -> Path:
    """samples/sim/walk.csv's first 50 epochs for T0 and, 1 ms later, the same ranges for T1."""
    lines = (SIM / "walk.csv").read_text().splitlines()
    rows = [lines[0]]
    for line in lines[1:51]:
        t, _tag, rest = line.split(",", 2)
        rows += [f"{t},T0,{rest}", f"{float(t) + 0.001!r},T1,{rest}"]
    path = tmp_path / "two.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def test_tum_one_file_per_tag(tmp_path) -> None:
    log = _two_tag_log(tmp_path)
    base = ("localize", log, "--site", SIM / "site.json", "--algo", "ils")
    out = run_uwb(*base, "-o", tmp_path / "track.tum")
    assert out.returncode == 0, out.stderr
    assert not (tmp_path / "track.tum").exists()
    ref = run_uwb(*base, "-o", tmp_path / "track.csv")
    assert ref.returncode == 0, ref.stderr
    with open(tmp_path / "track.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for tag in ("T0", "T1"):
        lines = (tmp_path / f"track.{tag}.tum").read_text().splitlines()
        mine = [r for r in rows if r["tag"] == tag and r["x"] and r["status"] == "ok"]  # ils: some suspect
        assert len(lines) == len(mine) and 0 < len(mine) < 50
        for line, row in zip(lines, mine):
            t, x, y, z, qx, qy, qz, qw = map(float, line.split())
            assert t == float(row["t"])
            assert (x, y, z, qx, qy) == pytest.approx((float(row["x"]), float(row["y"]), 0.0, 0.0, 0.0), abs=1e-6)
            assert qz ** 2 + qw ** 2 == pytest.approx(1.0)
    piped = run_uwb(*base, "--format", "tum", "-o", "-")
    assert piped.returncode == 1 and b"a TUM file holds one: give -o FILE.tum" in piped.stderr
    one = run_uwb(*LOCALIZE, "--format", "tum", "-o", "-")
    assert one.returncode == 0 and len(one.stdout.decode().splitlines()) == OK_ROWS  # ekf-c: the ok fixes


def test_tum_per_tag_files_are_all_checked_before_any_is_written(tmp_path) -> None:
    """hostile-input item 8: track.T1.tum a folder (or a recording) failed the run but track.T0.tum had been
    replaced already; now every tag's path is opened first and they are committed together."""
    log = _two_tag_log(tmp_path)
    base = ("localize", log, "--site", SIM / "site.json", "--algo", "ils", "-o", tmp_path / "track.tum")
    (tmp_path / "track.T0.tum").write_text("an older track\n")
    (tmp_path / "track.T1.tum").mkdir()
    r = run_uwb(*base)
    assert r.returncode == 1 and r.stderr.decode().splitlines()[-1] == (
        f"uwb: error: {tmp_path / 'track.T1.tum'}: is a directory; give a file name")
    assert (tmp_path / "track.T0.tum").read_text() == "an older track\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["track.T0.tum", "track.T1.tum", "two.csv"]  # no .part
    (tmp_path / "track.T1.tum").rmdir()
    r = run_uwb(*base)
    assert r.returncode == 0 and (tmp_path / "track.T0.tum").read_text() != "an older track\n"


def test_tum_refuses_its_input(tmp_path) -> None:
    log = tmp_path / "walk.tum"
    log.write_bytes((SIM / "walk.csv").read_bytes())
    out = run_uwb("localize", log, "--site", SIM / "site.json", "--algo", "ils", "-o", log)
    assert out.returncode == 1 and (SIM / "walk.csv").read_bytes() == log.read_bytes()


def _evo(tool: str, *args: object, cwd: Path) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name(tool)
    if not exe.exists():
        pytest.skip(f"{tool} is not installed (the test extra has evo)")
    env = dict(os.environ, MPLBACKEND="Agg", HOME=str(cwd))  # evo keeps its settings in ~/.evo
    return subprocess.run([str(exe), *map(str, args)], cwd=cwd, capture_output=True, env=env, timeout=300)


def _evo_ape_rmse(cwd: Path, truth: str, est: str) -> float:
    out = _evo("evo_ape", "tum", truth, est, "--save_results", "ape.zip", "--no_warnings", cwd=cwd)
    assert out.returncode == 0, out.stderr + out.stdout
    listing = subprocess.run([sys.executable, "-c", "import json, sys, zipfile; "
                              "print(json.loads(zipfile.ZipFile(sys.argv[1]).read('stats.json'))['rmse'])",
                              str(cwd / "ape.zip")], capture_output=True, text=True, check=True)
    (cwd / "ape.zip").unlink()
    return float(listing.stdout)


@pytest.mark.slow
def test_evo_ape_equals_bench_rmse(tmp_path) -> None:
    """evo_ape (translation, no alignment) on the TUM output, and on the ROS 2 and ROS 1 bags through
    evo_traj --save_as_tum, against the truth as TUM (the docs' awk line): bench's RMSE for ekf-c to 1e-6."""
    bench = run_uwb("bench", SIM / "walk.mcap", "--site", SIM / "site.json", "--truth", SIM / "truth.csv",
                    "--algo", "ekf-c", "--json", tmp_path / "r.json")
    assert bench.returncode == 0, bench.stderr
    rmse = next(m["rmse_m"] for m in json.loads((tmp_path / "r.json").read_text())["methods"] if m["name"] == "ekf-c")
    with open(SIM / "truth.csv", newline="") as f:
        truth = [f"{r['t']} {r['x']} {r['y']} 0 0 0 0 1" for r in csv.DictReader(f)]
    (tmp_path / "truth.tum").write_text("\n".join(truth) + "\n")
    for fmt, name in (("tum", "track.tum"), ("ros2", "track.mcap"), ("ros1", "track.bag")):
        out = run_uwb(*LOCALIZE, "--format", fmt, "-o", tmp_path / name)
        assert out.returncode == 0, out.stderr
    assert _evo_ape_rmse(tmp_path, "truth.tum", "track.tum") == pytest.approx(rmse, abs=1e-6)
    for kind, name in (("mcap", "track.mcap"), ("bag", "track.bag")):
        saved = _evo("evo_traj", kind, name, "/uwb/pose/T0", "--save_as_tum", cwd=tmp_path)
        assert saved.returncode == 0, saved.stderr + saved.stdout
        assert _evo_ape_rmse(tmp_path, "truth.tum", "uwb_pose_T0.tum") == pytest.approx(rmse, abs=1e-6)
        (tmp_path / "uwb_pose_T0.tum").unlink()


def test_without_the_ros_extra(tmp_path) -> None:
    """rosbags missing: a bag in or a bag out is one line naming the extra; TUM and uwb's own files need none."""
    from tests.io.ros_bags import walk_epochs, write_range_bag

    bag = write_range_bag(tmp_path / "walk.bag", "ros1", walk_epochs(5))
    hidden = tmp_path / "hide"
    hidden.mkdir()
    (hidden / "rosbags.py").write_text("raise ImportError('rosbags is hidden for this test')\n")
    env = {"PYTHONPATH": str(hidden)}
    info = run_uwb("info", bag, env=env)
    assert info.returncode == 1
    assert info.stderr.decode() == f"uwb: error: {bag}: reading a ROS 1 bag needs the 'ros' extra: pip install " \
                                   "'uwbcli[ros]'\n"
    out = run_uwb(*LOCALIZE, "--format", "ros2", "-o", tmp_path / "t.mcap", env=env)
    assert out.returncode == 1 and b"--format ros2 needs the 'ros' extra" in out.stderr
    assert not (tmp_path / "t.mcap").exists()
    tum = run_uwb(*LOCALIZE, "-o", tmp_path / "t.tum", env=env)
    assert tum.returncode == 0 and len((tmp_path / "t.tum").read_text().splitlines()) == OK_ROWS
    assert run_uwb("info", SIM / "walk.mcap", env=env).returncode == 0


def test_an_unknown_extension_names_every_track_format(tmp_path) -> None:
    """`-o track.db3` (a ROS 2 sqlite3 name) said 'pass --format csv or --format mcap', hiding ros2, ros1, tum."""
    out = run_uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ils", "-o", tmp_path / "t.db3")
    assert out.returncode == 1 and not (tmp_path / "t.db3").exists()
    assert out.stderr.decode() == (f"uwb: error: {tmp_path / 't.db3'}: cannot tell the format from extension '.db3'; "
                                   "pass --format csv, mcap, ros2, ros1 or tum\n")
    conv = run_uwb("convert", SIM / "walk.csv", "-o", tmp_path / "t.db3")  # convert writes range logs: csv, mcap
    assert conv.returncode == 1 and conv.stderr.decode().endswith("pass --format csv or mcap\n")


@pytest.mark.parametrize("fmt, name", [("ros2", "track.mcap"), ("ros1", "track.bag")])
def test_uwbs_own_ros_track_is_said_to_be_a_track_not_a_foreign_bag(tmp_path, fmt, name) -> None:
    """`uwb info track.bag` (localize --format ros1) listed its topics as `not uwb's, skipped` with the hint
    `name one with --ros-topic`; `uwb localize track.bag` said `no topic of a known range type (name one with
    --ros-topic ...)`: advice for a foreign bag. The track is named as one, as a CSV track is."""
    track = tmp_path / name
    made = run_uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ekf-c", "--format", fmt,
                   "-o", track)
    assert made.returncode == 0, made.stderr
    info = run_uwb("info", track)
    assert info.returncode == 0, info.stderr
    text = info.stdout.decode()
    assert "  not a range log: a track `uwb localize --format ros2|ros1` wrote (a pose per ok fix, for evo, RViz " \
           "and Foxglove)\n" in text
    assert "not uwb's" not in text and "--ros-topic" not in text
    assert "  topic /uwb/pose/T0: 597 messages (geometry_msgs/msg/PoseStamped)\n" in text
    again = run_uwb("localize", track, "--site", SIM / "site.json", "--algo", "ils", "-o", tmp_path / "t.csv")
    assert again.returncode == 1 and not (tmp_path / "t.csv").exists()
    assert again.stderr.decode() == (f"uwb: error: {track}: no epochs: not a range log: a track `uwb localize "
                                     "--format ros2|ros1` wrote (a pose per ok fix, for evo, RViz and Foxglove): "
                                     "give the range log it was made from\n")
