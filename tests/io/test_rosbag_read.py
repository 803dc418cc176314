"""ROS bags as range logs: bags built with rosbags' own writers (ROS 1, ROS 2 MCAP, ROS 2 sqlite3) read by
every stage, the default type maps, --ros-topic for any other type, the grouping rule, and bad values."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("rosbags")

from tests.conftest import SAMPLES, run_uwb  # noqa: E402
from tests.io.ros_bags import BagWriter, walk_epochs, write_range_bag  # noqa: E402
from uwbcli.errors import UwbError  # noqa: E402
from uwbcli.io.rangelog import RangeLogInfo, read_range_log  # noqa: E402
from uwbcli.io.rosbag_read import RosReadOptions, TopicMap, parse_topic_map, ros_options  # noqa: E402

SITE = SAMPLES / "sim" / "site.json"
# MILUV's uwb_ros/RangeStamped carries more than the reader uses: the bag's own definition is what decodes it
RANGE_STAMPED = ("std_msgs/Header header\nint32 from_id\nint32 to_id\nfloat64 range\nfloat64 bias\n"
                 "float64 tx1\nfloat64 rx1\nfloat64 covariance\n")


@pytest.mark.parametrize("kind", ["ros1", "mcap", "sqlite3"])
def test_each_storage_reads_back_the_walk(tmp_path, kind) -> None:
    epochs = walk_epochs(40)
    path = write_range_bag(tmp_path / ("walk.bag" if kind == "ros1" else "walk"), kind, epochs)
    info = RangeLogInfo(str(path))
    got = list(read_range_log(str(path), info))
    assert info.format == ("ros1" if kind == "ros1" else "ros2")
    assert [(e.tag, e.ranges) for e in got] == [("T0", r) for _, _, r in epochs]
    assert [e.t for e in got] == pytest.approx([t for t, _, _ in epochs], abs=1e-6)
    assert sorted(info.ros_topics) == ["/uwb/range_A0", "/uwb/range_A1", "/uwb/range_A2"]
    assert all(v["ranges"] == 40 for v in info.ros_topics.values())


def test_sqlite3_file_and_stdin(tmp_path) -> None:
    """A .db3 file alone (no metadata.yaml), and a bag piped on stdin, read as the directory does."""
    bag = write_range_bag(tmp_path / "walk", "sqlite3", walk_epochs(20))
    db3 = next(bag.glob("*.db3"))
    alone = tmp_path / "alone.db3"
    alone.write_bytes(db3.read_bytes())
    assert [e.ranges for e in read_range_log(str(alone))] == [r for _, _, r in walk_epochs(20)]
    ros1 = write_range_bag(tmp_path / "w.bag", "ros1", walk_epochs(20))
    out = run_uwb("info", "-", "--json", input=ros1.read_bytes())
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["format"] == "ros1" and summary["epochs"] == 20 and summary["tags"]["T0"]["epochs"] == 20
    mcap = write_range_bag(tmp_path / "w2", "mcap", walk_epochs(20))
    piped = run_uwb("convert", "-", "-o", "-", input=mcap.read_bytes())  # a ros2 MCAP on a pipe: told apart
    assert piped.returncode == 0, piped.stderr
    assert piped.stdout.decode().splitlines()[1:] == (SAMPLES / "sim" / "walk.csv").read_text().splitlines()[1:21]


def test_stages_read_a_bag_as_they_read_the_mcap(tmp_path) -> None:
    """convert, localize and bench on a ROS 1 bag give what they give on walk.mcap (the same values)."""
    bag = write_range_bag(tmp_path / "walk.bag", "ros1", walk_epochs())
    conv = run_uwb("convert", bag, "-o", tmp_path / "walk.csv")
    assert conv.returncode == 0, conv.stderr
    assert (tmp_path / "walk.csv").read_text().splitlines()[1:] == \
        (SAMPLES / "sim" / "walk.csv").read_text().splitlines()[1:]
    reports = {}
    for name, log in (("bag", bag), ("mcap", SAMPLES / "sim" / "walk.mcap")):
        out = run_uwb("bench", log, "--site", SITE, "--truth", SAMPLES / "sim" / "truth.csv", "--algo",
                      "ekf-c,dsrm", "--json", tmp_path / f"{name}.json")
        assert out.returncode == 0, out.stderr
        reports[name] = {m["name"]: m["rmse_m"] for m in json.loads((tmp_path / f"{name}.json").read_text())["methods"]}
    assert reports["bag"] == pytest.approx(reports["mcap"], abs=1e-9)


def test_calibrate_from_a_bag_walk(tmp_path) -> None:
    bag = write_range_bag(tmp_path / "walk.bag", "ros1", walk_epochs())
    tables = []
    for log in (bag, SAMPLES / "sim" / "walk.mcap"):
        out = run_uwb("calibrate", "--from-walk", log, "--site", SITE, "-q", "-o", "-")
        assert out.returncode == 0, out.stderr
        tables.append([(c["anchor"], c["bias_m"], c["scale_factor_error"])
                       for c in json.loads(out.stdout)["channels"]])
    assert [a for a, _, _ in tables[0]] == [a for a, _, _ in tables[1]]
    assert [b for _, b, _ in tables[0]] == pytest.approx([b for _, b, _ in tables[1]], abs=1e-6)


def test_miluv_range_stamped_two_tags_interleaved(tmp_path) -> None:
    """uwb_ros/RangeStamped: tag = from_id, anchor = to_id; two tags' ranges interleaved form their own
    epochs; a range to an anchor already in the open epoch starts the next one."""
    path = tmp_path / "miluv.bag"
    with BagWriter(path, "ros1", {"uwb_ros/msg/RangeStamped": RANGE_STAMPED}) as bag:
        Msg = bag.store.types["uwb_ros/msg/RangeStamped"]
        t0 = 1700000000.0
        for k in range(3):
            for j, anchor in enumerate((10, 11, 12)):
                for tag in (1, 2):
                    t = t0 + 0.1 * k + 0.01 * j + 0.001 * tag
                    msg = Msg(header=bag.header(t, "uwb"), from_id=tag, to_id=anchor, range=1.0 + k + 0.1 * j,
                              bias=0.0, tx1=0.0, rx1=0.0, covariance=0.01)
                    bag.write("/ifo001/uwb/range", "uwb_ros/msg/RangeStamped", msg, int(t * 1e9))
    got = list(read_range_log(str(path)))
    assert [e.tag for e in got] == ["1", "2"] * 3
    assert got[0].ranges == {"10": 1.0, "11": 1.1, "12": 1.2}
    assert got[4].ranges == {"10": 3.0, "11": 3.1, "12": 3.2}
    assert got[0].t == pytest.approx(t0 + 0.001)


def _custom_bag(tmp_path, values, name="custom.bag"):
    """my_msgs/Dist (no header): anchor_name, meters, who; one message per range."""
    path = tmp_path / name
    with BagWriter(path, "ros1", {"my_msgs/msg/Dist": "string anchor_name\nfloat32 meters\nstring who\n"}) as bag:
        Dist = bag.store.types["my_msgs/msg/Dist"]
        for i, (anchor, meters) in enumerate(values):
            bag.write("/tag/dist", "my_msgs/msg/Dist", Dist(anchor_name=anchor, meters=meters, who="TagB"),
                      1_700_000_000_000_000_000 + i * 10_000_000)
        text = bag.store.types["std_msgs/msg/String"](data="hello")
        bag.write("/chatter", "std_msgs/msg/String", text, 1_700_000_000_000_000_000)
    return path


def test_any_type_through_ros_topic_options(tmp_path) -> None:
    path = _custom_bag(tmp_path, [("A0", 1.5), ("A1", 2.5), ("A0", 1.25), ("A1", 2.25)])
    listed = run_uwb("info", path)  # a bag with no known range type: listed, with the way to map it
    assert listed.returncode == 0, listed.stderr
    assert "topic /tag/dist: 4 messages (schema my_msgs/msg/Dist, ros1): not uwb's, skipped" in listed.stdout.decode()
    assert "no topic of a known range type: name one with --ros-topic" in listed.stdout.decode()
    bare = run_uwb("convert", path, "-o", "-")
    assert bare.returncode == 1
    assert b"no topic of a known range type" in bare.stderr and b"/tag/dist (my_msgs/msg/Dist)" in bare.stderr
    spec = "/tag/dist:range=meters,anchor=anchor_name,tag=who"
    out = run_uwb("convert", path, "--ros-topic", spec, "-o", "-")
    assert out.returncode == 0, out.stderr
    assert out.stdout.decode().splitlines() == ["t,tag,A0,A1", "1700000000.0,TagB,1.5,2.5",
                                                "1700000000.02,TagB,1.25,2.25"]
    fixed = run_uwb("convert", path, "--ros-topic", "/tag/dist:range=meters,anchor=anchor_name,tag=@T7", "-o", "-")
    assert fixed.stdout.decode().splitlines()[1].startswith("1700000000.0,T7,")
    info = run_uwb("info", path, "--ros-topic", spec)
    text = info.stdout.decode()
    assert "topic /tag/dist: 4 messages (my_msgs/msg/Dist): 4 ranges read as range=meters,tag=who," \
           "anchor=anchor_name" in text
    assert "topic /chatter: 1 messages (schema std_msgs/msg/String, ros1): not uwb's, skipped" in text


def test_window_splits_epochs(tmp_path) -> None:
    path = _custom_bag(tmp_path, [("A0", 1.0), ("A1", 2.0), ("A2", 3.0)])  # 10 ms apart
    spec = TopicMap(range="meters", anchor="anchor_name")
    for window, expected in ((0.05, [{"A0": 1.0, "A1": 2.0, "A2": 3.0}]),
                             (0.015, [{"A0": 1.0, "A1": 2.0}, {"A2": 3.0}])):
        with ros_options(RosReadOptions(topics={"/tag/dist": spec}, window_s=window)):
            assert [e.ranges for e in read_range_log(str(path))] == expected


@pytest.mark.parametrize(("values", "message"), [
    ([("A0", -1.0)], "range -1.0 is negative"),
    ([("A0", float("nan"))], "range nan is not a finite number"),
    ([("A/0", 1.0)], "bad anchor id"),
])
def test_bad_values_name_topic_and_message(tmp_path, values, message) -> None:
    path = _custom_bag(tmp_path, [("A1", 1.0), *values])
    out = run_uwb("convert", path, "--ros-topic", "/tag/dist:range=meters,anchor=anchor_name", "-o", "-")
    assert out.returncode == 1
    line = out.stderr.decode().strip()
    assert line.startswith(f"uwb: error: {path}: message 2 on /tag/dist (log time ") and message in line, line
    assert len(line.splitlines()) == 1


def test_option_errors(tmp_path) -> None:
    path = _custom_bag(tmp_path, [("A0", 1.0)])
    missing = run_uwb("info", path, "--ros-topic", "/nope:range=x,anchor=y")
    assert missing.returncode == 1 and b"--ros-topic /nope: no such topic in the bag" in missing.stderr
    no_field = run_uwb("info", path, "--ros-topic", "/tag/dist:range=distance,anchor=anchor_name")
    assert no_field.returncode == 1 and b"the message has no field 'distance'" in no_field.stderr
    unknown_type = run_uwb("info", path, "--ros-topic", "/chatter")
    assert unknown_type.returncode == 1 and b"is not a known range type: name its fields" in unknown_type.stderr
    bad = run_uwb("info", path, "--ros-topic", "/tag/dist:meters")
    assert bad.returncode == 2 and b"expected key=value" in bad.stderr
    with pytest.raises(ValueError, match="time source"):
        parse_topic_map("/t:time=now")


def test_sensor_range_rep117_and_log_time(tmp_path) -> None:
    """An infinite sensor_msgs/Range is no reading (skipped, counted); --ros-time log stamps by receive time."""
    path = tmp_path / "r.bag"
    with BagWriter(path, "ros1") as bag:
        bag.sensor_range("/r0", 100.0, "/A0", 4.0, log_time_ns=105 * 10**9)  # a ROS 1 frame id: /A0 is A0
        bag.sensor_range("/r1", 100.0, "A1", float("inf"), log_time_ns=105 * 10**9)
    info = RangeLogInfo(str(path))
    assert [(e.t, e.ranges) for e in read_range_log(str(path), info)] == [(100.0, {"A0": 4.0})]
    assert info.ros_topics["/r1"]["skipped"] == 1
    with ros_options(RosReadOptions(time="log", tag="rover")):
        assert [(e.t, e.tag) for e in read_range_log(str(path))] == [(105.0, "rover")]


def test_dwm1001_driver_messages(tmp_path) -> None:
    """dwm1001c_ros/UWBMeas (a list of anchors per update: one epoch) and localizer_dwm1001/Anchor (one per
    anchor topic), with the drivers' own definitions embedded."""
    path = tmp_path / "dwm.bag"
    defs = {"dwm1001c_ros/msg/Anchor": "string id\ngeometry_msgs/Point location\nfloat64 dist\n",
            "dwm1001c_ros/msg/UWBMeas": "dwm1001c_ros/Anchor[] measurements\n",
            "localizer_dwm1001/msg/Anchor": "string id\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 distance\n"}
    with BagWriter(path, "ros1", defs) as bag:
        t = bag.store.types
        point = t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0)
        meas = t["dwm1001c_ros/msg/UWBMeas"](measurements=[t["dwm1001c_ros/msg/Anchor"](id=a, location=point, dist=d)
                                                           for a, d in (("0C2B", 3.02), ("1D4A", 4.5))])
        bag.write("/uwb/5772/distances", "dwm1001c_ros/msg/UWBMeas", meas, 10**9)
        bag.write("/dwm1001/anchor0", "localizer_dwm1001/msg/Anchor",
                  t["localizer_dwm1001/msg/Anchor"](id="AN0", x=0.0, y=0.0, z=0.0, distance=2.5), 3 * 10**9)
    with ros_options(RosReadOptions(tag="5772")):
        got = [(e.t, e.tag, e.ranges) for e in read_range_log(str(path))]
    assert got == [(1.0, "5772", {"0C2B": 3.02, "1D4A": 4.5}), (3.0, "5772", {"AN0": 2.5})]


def test_not_a_bag(tmp_path) -> None:
    fake = tmp_path / "x.bag"
    fake.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 10)
    with pytest.raises(UwbError, match="not a readable ROS bag"):
        list(read_range_log(str(fake)))


def test_tag_from_the_topic_name(tmp_path) -> None:
    """sensor_msgs/Range on /<tag>/range_<anchor>: --ros-tag topic:1 names each message's tag; a part the
    topic lacks is an error naming it."""
    epochs = walk_epochs(10)
    path = tmp_path / "tags.bag"
    with BagWriter(path, "ros1") as bag:
        for t, _, ranges in epochs:
            for tag, dt in (("T0", 0.0), ("T1", 0.002)):
                for anchor, value in ranges.items():
                    bag.sensor_range(f"/{tag}/range_{anchor}", t + dt, anchor, value)
    out = run_uwb("convert", path, "--ros-tag", "topic:1", "-o", "-")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.decode().splitlines()
    assert len(lines) == 21 and [line.split(",")[1] for line in lines[1:]] == ["T0", "T1"] * 10
    assert lines[2].split(",")[2:] == [repr(v) for v in epochs[0][2].values()]
    bad = run_uwb("info", path, "--ros-tag", "topic:3")
    assert bad.returncode == 1 and b"topic:3: topic /T0/range_A0 has 2 parts" in bad.stderr
    bad_id = run_uwb("info", path, "--ros-tag", "T:0")
    assert bad_id.returncode == 2 and b"Invalid value for --ros-tag" in bad_id.stderr


def test_the_range_types_the_output_guard_knows_are_the_ones_read() -> None:
    """recording_guard knows a ROS range bag by schemas.ROS_RANGE_TYPES (without loading this reader): the same
    types as KNOWN_TYPES, so a bag the reader reads as a range log is never written over."""
    from uwbcli.io.rosbag_read import KNOWN_TYPES
    from uwbcli.io.schemas import ROS_RANGE_TYPES

    assert tuple(KNOWN_TYPES) == ROS_RANGE_TYPES


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_header_stamps_left_at_zero_say_ros_time_log(tmp_path, kind) -> None:
    """A driver that never sets header.stamp (every stamp 0, the receive times right): before, every epoch was at
    t=0 with only 'duplicated rows, or a clock that did not advance?', nothing pointing at --ros-time log."""
    epochs = walk_epochs(30)
    path = tmp_path / ("zero.bag" if kind == "ros1" else "zero")
    with BagWriter(path, kind) as bag:
        for t, _tag, ranges in epochs:
            for anchor, value in ranges.items():
                bag.sensor_range(f"/uwb/range_{anchor}", 0.0, anchor, value, log_time_ns=int(round(t * 1e9)))
    log = path if kind == "ros1" else next(path.glob("*.mcap"))
    out = run_uwb("localize", log, "--site", SITE, "--algo", "ils", "-o", tmp_path / "t.csv")
    assert out.returncode == 0, out.stderr
    lines = out.stderr.decode().splitlines()
    for anchor in ("A0", "A1", "A2"):
        assert f"uwb: warning: {log}: topic /uwb/range_{anchor}: every header stamp is 0 (30 messages: the driver " \
               "did not set it?): their epochs are all at t=0; --ros-time log reads the bag's receive time" in lines
    by_log = run_uwb("localize", log, "--site", SITE, "--algo", "ils", "--ros-time", "log", "-o", tmp_path / "l.csv")
    assert by_log.returncode == 0 and b"header stamp" not in by_log.stderr, by_log.stderr
    times = [float(r.split(",")[0]) for r in (tmp_path / "l.csv").read_text().splitlines()[1:]]
    assert times == pytest.approx([t for t, _, _ in epochs], abs=1e-6)
    info = run_uwb("info", log)
    assert b"every header stamp is 0" in info.stderr + info.stdout


def test_a_sweep_longer_than_the_window_says_ros_window(tmp_path) -> None:
    """A per-anchor driver whose three ranges of a sweep come 30 ms apart (60 ms a sweep, over the 50 ms
    --ros-window): every epoch was split (60 sweeps: 90 epochs of 2 ranges, 0 fixes; the 600-epoch walk: 901),
    ils said nothing, ekf-c blamed 'too few anchors in range, or in the site file?'. A warning names --ros-window."""
    path = tmp_path / "stagger.bag"
    with BagWriter(path, "ros1") as bag:
        for t, _tag, ranges in walk_epochs(60):
            for k, (anchor, value) in enumerate(ranges.items()):
                bag.sensor_range(f"/uwb/range_{anchor}", t + 0.03 * k, anchor, value)
    out = run_uwb("localize", path, "--site", SITE, "--algo", "ils", "-o", tmp_path / "t.csv")
    assert out.returncode == 0, out.stderr
    assert f"uwb: warning: {path}: 89 of 90 epochs were closed by --ros-window 0.05 s before a range to an anchor " \
           "they lacked (up to 0.0748 s after the epoch's first range): if one sweep of the anchors takes longer, " \
           "pass a larger --ros-window" in out.stderr.decode().splitlines()
    wide = run_uwb("localize", path, "--site", SITE, "--algo", "ils", "--ros-window", "0.09", "-o", tmp_path / "w.csv")
    assert wide.returncode == 0 and b"--ros-window" not in wide.stderr, wide.stderr
    assert len((tmp_path / "w.csv").read_text().splitlines()) == 61


def test_real_dropouts_are_not_a_window_split(tmp_path) -> None:
    """A range that drops out now and then (20 %, seeded) is no sweep longer than the window: the next sweep's
    first range, 0.1 s on, closes an epoch that lacked its anchor, but not a window's length after the epoch's
    latest range. Before: '119 of 595 epochs were closed by --ros-window' at 20 % dropouts, 35 of 600 at 5 %,
    and the advice (a larger --ros-window) would merge ranges a sweep apart."""
    import random

    rng = random.Random(3)
    path = tmp_path / "drop.bag"
    with BagWriter(path, "ros1") as bag:
        for t, _tag, ranges in walk_epochs():
            for k, (anchor, value) in enumerate(ranges.items()):
                if rng.random() >= 0.2:
                    bag.sensor_range(f"/uwb/range_{anchor}", t + 0.01 * k, anchor, value)
    info = RangeLogInfo(str(path))
    epochs = list(read_range_log(str(path), info))
    assert len(epochs) > 500
    assert not [n for n in info.notes if "--ros-window" in n], info.notes


def test_a_few_header_stamps_at_zero_are_named_too(tmp_path) -> None:
    """Three of 100 sweeps with header.stamp 0 (a driver that sometimes leaves it unset) said only '2 backward
    time jump(s) ... (a spliced log?)' and '2 gap(s) longer than 5 s': the zero stamps are named now, per topic."""
    path = tmp_path / "few.bag"
    with BagWriter(path, "ros1") as bag:
        for i, (t, _tag, ranges) in enumerate(walk_epochs(100)):
            for anchor, value in ranges.items():
                bag.sensor_range(f"/uwb/range_{anchor}", 0.0 if i in (10, 50, 51) else t, anchor, value,
                                 log_time_ns=int(round(t * 1e9)))
    info = RangeLogInfo(str(path))
    list(read_range_log(str(path), info))
    assert [n for n in info.notes if "stamp" in n] == [
        f"topic /uwb/range_{a}: 3 of 100 header stamps are 0 (the driver did not set them?): their epochs are at "
        "t=0; --ros-time log reads the bag's receive time" for a in ("A0", "A1", "A2")]
