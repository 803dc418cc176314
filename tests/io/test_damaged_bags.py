"""ROS bags damaged (not cut short), hostile --ros-topic maps, and a bag on stdin: one error line each (no
traceback), the other logs of a run done, and no scratch copy left behind."""

from __future__ import annotations

import os
import re
import struct
import subprocess

import pytest

pytest.importorskip("rosbags")

from tests.conftest import SAMPLES, run_uwb, uwb_executable  # noqa: E402
from tests.io.ros_bags import BagWriter, walk_epochs, write_range_bag  # noqa: E402
from uwbcli.errors import UwbError  # noqa: E402
from uwbcli.io.rangelog import RangeLogInfo, read_range_log  # noqa: E402
from uwbcli.io.rosbag_read import RosReadOptions, parse_topic_map, ros_options  # noqa: E402

SITE = SAMPLES / "sim" / "site.json"


def _damaged_ros1(tmp_path):
    """The walk as a ROS 1 bag whose 901st message record declares a 2 GiB header field: the bag opens (its
    index is whole), the damage is met while its messages are read."""
    bag = write_range_bag(tmp_path / "w.bag", "ros1", walk_epochs())
    data = bytearray(bag.read_bytes())
    at = [m.start() for m in re.finditer(b"op=\x02", data)][900] - 4
    data[at:at + 4] = b"\xff\xff\xff\x7f"
    damaged = tmp_path / "damaged.bag"
    damaged.write_bytes(bytes(data))
    return damaged


def _damaged_ros2_chunk(tmp_path):
    """A ROS 2 MCAP of 40 epochs in 3 chunks (a 300 kB image every 5 epochs beside the ranges, as
    tests/io/test_rosbag_cut.py makes them) whose second chunk's first record claims 1 TiB."""
    import numpy as np
    from mcap.reader import make_reader

    with BagWriter(tmp_path / "walk", "mcap") as writer:
        image = writer.store.types["sensor_msgs/msg/Image"]
        for i, (t, _tag, ranges) in enumerate(walk_epochs(40)):
            for anchor, value in ranges.items():
                writer.sensor_range(f"/uwb/range_{anchor}", t, anchor, value)
            if i % 5 == 0:
                pixels = np.full(300_000, i, dtype=np.uint8)
                writer.write("/camera", "sensor_msgs/msg/Image",
                             image(header=writer.header(t, "cam"), height=1, width=pixels.size, encoding="mono8",
                                   is_bigendian=0, step=pixels.size, data=pixels), int(t * 1e9) + 1)
    whole = next((tmp_path / "walk").glob("*.mcap"))
    with open(whole, "rb") as f:
        chunks = sorted(c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes)
    data = bytearray(whole.read_bytes())
    at = chunks[1] + 9 + 28  # the chunk's compression string, after its record header and four fields
    records = at + 4 + struct.unpack_from("<I", data, at)[0] + 8
    data[records + 1:records + 9] = struct.pack("<Q", 1 << 40)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    return damaged


def _one_error(out, name: str) -> str:
    """The run's one ``uwb: error: NAME: ...`` line (no traceback)."""
    err = out.stderr.decode()
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith("uwb: error:")]
    assert len(lines) == 1 and lines[0].startswith(f"uwb: error: {name}: "), err
    return lines[0]


def test_a_damaged_ros1_bag_is_one_error(tmp_path) -> None:
    """rosbags' errors on damaged bytes (ReaderError, OverflowError, KeyError, ...) are one UwbError naming the
    file; the epochs before the damage are read (yielded) first."""
    bag = _damaged_ros1(tmp_path)
    got = []
    with pytest.raises(UwbError, match=r"not a readable ROS bag: Declared field size is too large") as err:
        got.extend(read_range_log(str(bag)))
    assert err.value.source == str(bag)
    assert len(got) == 299  # 900 messages (3 anchors each epoch) read


def test_a_damaged_chunk_of_a_ros2_mcap_is_skipped_with_a_warning(tmp_path) -> None:
    """As uwb's own MCAP files: rosbags stops at the chunk (a traceback before); uwb's record reader skips it, says
    so, and reads the chunks after it."""
    bag = _damaged_ros2_chunk(tmp_path)
    info = RangeLogInfo(str(bag))
    got = list(read_range_log(str(bag), info))
    assert len(got) == 20 and got[-1].t > 1765584003.5  # 40 epochs less the 20 of chunk 2 (1.6 .. 3.5 s)
    [line] = info.warnings()
    assert line.startswith(f"{bag}: damaged chunk 2 of 3 at byte ") and "skipped, 64 messages lost" in line
    assert "20 on /uwb/range_A0, 20 on /uwb/range_A1, 20 on /uwb/range_A2" in line
    single = tmp_path / "single.mcap"  # samples/ros/walk_ros2.mcap: one chunk, its first record's size broken
    data = bytearray((SAMPLES / "ros" / "walk_ros2.mcap").read_bytes())
    data[100:104] = b"\xff\xff\xff\x7f"
    single.write_bytes(bytes(data))
    out = run_uwb("localize", single, "--site", SITE, "--algo", "ils", "-o", tmp_path / "o.csv")
    assert out.returncode == 1
    assert _one_error(out, str(single)).endswith("no epochs: 1 damaged chunk(s) skipped: no range message could be "
                                                 "read")


def test_a_damaged_bag_is_one_error_line_on_the_command_line(tmp_path) -> None:
    bag = _damaged_ros1(tmp_path)
    out = run_uwb("info", bag)
    assert out.returncode == 1
    assert "not a readable ROS bag" in _one_error(out, str(bag))
    piped = run_uwb("info", "-", input=bag.read_bytes())
    assert piped.returncode == 1 and "not a readable ROS bag" in _one_error(piped, "<stdin>")


def test_a_damaged_bag_among_several_logs_fails_alone(tmp_path) -> None:
    """The logs before and after the damaged bag are done (before: a traceback, the third log never done)."""
    bag = _damaged_ros1(tmp_path)
    after = tmp_path / "after.csv"
    after.write_bytes((SAMPLES / "sim" / "walk.csv").read_bytes())
    out = run_uwb("localize", SAMPLES / "sim" / "walk.mcap", bag, after, "--site", SITE, "--algo", "ils",
                  "-o", f"{tmp_path}/tracks/")
    assert out.returncode == 1
    assert "not a readable ROS bag" in _one_error(out, str(bag))
    tracks = tmp_path / "tracks"
    assert {p: len((tracks / p).read_text().splitlines()) for p in os.listdir(tracks)} == \
        {"walk.csv": 601, "after.csv": 601}


def test_items_on_a_field_that_is_not_a_list() -> None:
    bag = SAMPLES / "ros" / "walk_ros2.mcap"
    out = run_uwb("info", bag, "--ros-topic", "/uwb/range_A0:items=header")
    assert out.returncode == 1
    line = _one_error(out, f"{bag}: message 1 on /uwb/range_A0 (log time 1765584000.000690937 s)")
    assert line.endswith("items field 'header' holds std_msgs__msg__Header, not a list of messages")
    with ros_options(RosReadOptions(topics=dict([parse_topic_map("/uwb/range_A0:items=range")]))), \
            pytest.raises(UwbError, match="items field 'range' holds float, not a list of messages"):
        list(read_range_log(str(bag)))


def test_a_bag_on_stdin_leaves_no_copy_when_the_reader_stops_early(tmp_path) -> None:
    """`... | uwb localize - -o - | head -1`: the pipe closes with the bag half read; its scratch copy (in
    TMPDIR) is removed all the same (before: left in /tmp, the size of the bag)."""
    walk = walk_epochs()
    four = [(t + k * 60.0, tag, ranges) for k in range(4) for t, tag, ranges in walk]  # 4 walks: 2 chunks
    bag = write_range_bag(tmp_path / "w.bag", "ros1", four)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = {**os.environ, "TMPDIR": str(scratch)}
    env.pop("PYTHONUNBUFFERED", None)
    with open(bag, "rb") as stdin:
        proc = subprocess.Popen([uwb_executable(), "localize", "-", "--site", SITE, "--algo", "ekf-c", "-o", "-"],
                                stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        assert proc.stdout is not None and proc.stdout.readline().startswith(b"t,tag,")
        proc.stdout.close()
        _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert b"stdout was closed" in err  # stopped before the end of the bag
    assert os.listdir(scratch) == []
