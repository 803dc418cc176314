"""ROS bags cut short (a crash or a power loss during the recording): a ROS 2 MCAP keeps its complete chunks (before:
"not a readable ROS bag: File end magic is invalid", the whole session lost), a bag directory without its
metadata.yaml (or with a cut one) reads the .mcap inside with a warning, a ROS 1 bag cut short is one clear line.
The bags are made by rosbags' own writers (tests/io/ros_bags.py); rosbags closes a chunk past 1 MiB, so a camera topic
(300 kB images, as a real recording has) beside the ranges makes a bag of several chunks."""

from __future__ import annotations

import json
import re

import pytest

pytest.importorskip("rosbags")

from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from tests.conftest import SAMPLES, examples, run_uwb  # noqa: E402
from tests.io.ros_bags import BagWriter, walk_epochs, write_range_bag  # noqa: E402
from uwbcli.errors import UwbError  # noqa: E402
from uwbcli.io.rangelog import RangeLogInfo, read_range_log  # noqa: E402

EPOCHS = 40
CUT = "the file is cut short at byte"


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A ROS 2 MCAP bag directory (rosbags' writer): the walk's ranges and a 300 kB image every 5 epochs (4 chunks)."""
    import numpy as np

    path = tmp_path_factory.mktemp("cut") / "walk"
    with BagWriter(path, "mcap") as writer:
        image = writer.store.types["sensor_msgs/msg/Image"]
        for i, (t, _tag, ranges) in enumerate(walk_epochs(EPOCHS)):
            for anchor, value in ranges.items():
                writer.sensor_range(f"/uwb/range_{anchor}", t, anchor, value)
            if i % 5 == 0:
                pixels = np.full(300_000, i, dtype=np.uint8)
                msg = image(header=writer.header(t, "cam"), height=1, width=pixels.size, encoding="mono8",
                            is_bigendian=0, step=pixels.size, data=pixels)
                writer.write("/camera", "sensor_msgs/msg/Image", msg, int(t * 1e9) + 1)
    return path


def _ranges(path, info: RangeLogInfo | None = None) -> list[tuple[float, str, float]]:
    """Every range read, in order: (t, anchor, range)."""
    return [(e.t, a, r) for e in read_range_log(str(path), info) for a, r in e.ranges.items()]


@pytest.fixture(scope="module")
def whole(bag) -> list[tuple[float, str, float]]:
    return _ranges(next(bag.glob("*.mcap")))


def test_the_whole_bag_has_several_chunks(bag, whole) -> None:
    info = RangeLogInfo("x")
    assert len(_ranges(next(bag.glob("*.mcap")), info)) == len(whole) == 3 * EPOCHS
    assert not info.mcap.truncated and not info.notes


@given(st.floats(0.0, 1.0))
@examples(12)
def test_any_cut_keeps_a_prefix_of_the_messages(bag, whole, tmp_path_factory, share) -> None:
    data = next(bag.glob("*.mcap")).read_bytes()
    cut = tmp_path_factory.mktemp("c") / "cut.mcap"
    size = int(share * (len(data) - 1))
    cut.write_bytes(data[:size])
    info = RangeLogInfo(str(cut))
    try:
        got = _ranges(cut, info)
    except UwbError as err:  # a cut inside the header: no MCAP to read, one line
        assert size < 64 and "\n" not in str(err)
        return
    assert got == whole[:len(got)]  # a prefix, never garbage
    assert info.mcap.truncated and info.format in ("ros2", "mcap", "csv")
    assert any(w.startswith(f"{cut}: {CUT} ") for w in info.warnings()) or info.format != "ros2"


def test_a_cut_in_the_summary_keeps_every_message(bag, whole, tmp_path) -> None:
    data = next(bag.glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-1])
    info = RangeLogInfo(str(cut))
    assert _ranges(cut, info) == whole
    [line] = [w for w in info.warnings() if CUT in w]
    assert f"({3 * EPOCHS + EPOCHS // 5} messages kept, the last at log time " in line


def test_cut_bag_directories(bag, whole, tmp_path) -> None:
    """A bag directory with a cut .mcap, without metadata.yaml, with a cut one (the .mcap whole)."""
    data = next(bag.glob("*.mcap")).read_bytes()
    cut = data[:len(data) * 2 // 3]
    meta = (bag / "metadata.yaml").read_text()
    for name, mcap, yaml, note in (("with_meta", cut, meta, None), ("no_meta", cut, None, "has no metadata.yaml"),
                                   ("half_meta", data, meta[:300], "metadata.yaml does not read (cut short?: ")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "walk.mcap").write_bytes(mcap)
        if yaml is not None:
            (tmp_path / name / "metadata.yaml").write_text(yaml)
        info = RangeLogInfo(name)
        got = _ranges(tmp_path / name, info)
        assert got == whole[:len(got)] and (len(got) == len(whole)) == (mcap is data), name
        assert len(info.notes) == (note is not None) and all(note in n for n in info.notes), info.notes
        assert all(n.endswith("read its .mcap file(s) instead: walk.mcap") for n in info.notes)
        assert info.mcap.truncated == (mcap is cut)


def test_cut_bags_through_the_cli(bag, tmp_path) -> None:
    """`uwb info -` of a cut bag says where it was cut and what was kept; convert reads a directory of it, with the
    note of a directory without its metadata.yaml and convert's line for a cut uwb MCAP."""
    data = next(bag.glob("*.mcap")).read_bytes()
    cut = data[:len(data) * 2 // 3]
    info = run_uwb("info", "-", input=cut)
    assert info.returncode == 0, info.stderr
    [line] = [w.strip() for w in info.stdout.decode().splitlines() if CUT in w]
    assert line.startswith(f"{CUT} ") and " messages kept, the last at log time " in line
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "walk_0.mcap").write_bytes(cut)
    proc = run_uwb("convert", tmp_path / "bag", "-o", "-")
    assert proc.returncode == 0 and b"(input was cut short: kept every complete chunk)" in proc.stderr
    assert f"uwb: warning: {tmp_path / 'bag'}: the bag directory has no metadata.yaml".encode() in proc.stderr
    assert 0 < len(proc.stdout.decode().splitlines()) - 1 < EPOCHS


def test_a_cut_before_any_chunk_says_so(bag, tmp_path) -> None:
    data = next(bag.glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:100_000])  # inside the first chunk
    info = RangeLogInfo(str(cut))
    assert _ranges(cut, info) == []
    from uwbcli.io.rangelog import no_epochs_reason

    assert no_epochs_reason(info).endswith(" (a crash or a cut pipe): every complete chunk was read (0 messages "
                                           "kept): no range message was in it")
    proc = run_uwb("info", cut)  # no topic was read: not a hint to name one, the cut line says why
    assert proc.returncode == 0 and CUT in proc.stdout.decode() and b"--ros-topic" not in proc.stdout, proc.stdout


@pytest.fixture(scope="module")
def ros1_bag(tmp_path_factory):
    """A ROS 1 bag of 200 epochs in chunks of about 4 kB (rosbags' writer), and every range it holds."""
    path = tmp_path_factory.mktemp("ros1") / "walk.bag"
    with BagWriter(path, "ros1") as writer:
        writer.writer.chunk_threshold = 4096
        for t, _tag, ranges in walk_epochs(200):
            for anchor, value in ranges.items():
                writer.sensor_range(f"/uwb/range_{anchor}", t, anchor, value)
    return path, _ranges(path)


@given(st.floats(0.0, 1.0))
@examples(12)
def test_a_ros1_bag_cut_anywhere_keeps_a_prefix(ros1_bag, tmp_path_factory, share) -> None:
    """Before: "not a readable ROS bag: Bag index looks damaged" (rosbags' reader needs the index at the end)."""
    path, whole = ros1_bag
    data = path.read_bytes()
    cut = tmp_path_factory.mktemp("c") / "cut.bag"
    cut.write_bytes(data[:int(share * (len(data) - 1))])
    info = RangeLogInfo(str(cut))
    try:
        got = _ranges(cut, info)
    except UwbError as err:  # cut inside the bag's header record: one line
        assert len(cut.read_bytes()) < 4200 and "\n" not in str(err)
        return
    assert got == whole[:len(got)] and info.format == "ros1" and info.mcap.truncated
    [line] = [w for w in info.warnings() if CUT in w]
    assert f"({sum(t.messages for t in info.mcap.topics.values())} messages kept" in line


def _compressed_bag(path, compression: str = "BZ2"):
    """A ROS 1 bag of 200 epochs in compressed chunks of about 4 kB."""
    from rosbags.rosbag1 import Writer

    writer = BagWriter(path, "ros1")
    writer.writer.set_compression(getattr(Writer.CompressionFormat, compression))
    writer.writer.chunk_threshold = 4096
    with writer:
        for t, _tag, ranges in walk_epochs(200):
            for anchor, value in ranges.items():
                writer.sensor_range(f"/uwb/range_{anchor}", t, anchor, value)
    return path


@pytest.mark.parametrize("compression", ["BZ2", "LZ4"])
def test_a_compressed_ros1_bag_cut_short_and_a_damaged_chunk(ros1_bag, tmp_path, compression) -> None:
    """Compressed chunks decompress as rosbags' reader does; one that does not is skipped and said, the rest kept."""
    data = _compressed_bag(tmp_path / "walk.bag", compression).read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[:len(data) * 3 // 4])
    got = _ranges(cut)
    assert 0 < len(got) < len(ros1_bag[1]) and got == ros1_bag[1][:len(got)]
    second = data.index(b"op=\x05", data.index(b"op=\x05") + 1)  # the second chunk's header
    broken = bytearray(data[:len(data) * 3 // 4])
    broken[second + 200: second + 260] = bytes(60)  # inside its compressed data
    cut.write_bytes(bytes(broken))
    info = RangeLogInfo(str(cut))
    kept = _ranges(cut, info)
    assert len(kept) < len(got) and set(kept) < set(got) and kept[:10] == got[:10]
    [damage] = info.damage_warnings()
    lost = len(got) - len(kept)
    assert "damaged chunk 2 of " in damage and f": {compression.lower()} data does not decompress: skipped, " \
        f"{lost} messages lost (" in damage, damage


def test_a_bag_directory_of_several_mcap_files_without_metadata(tmp_path) -> None:
    """A recording split in files (walk_0.mcap, walk_1.mcap, ... walk_10.mcap), its metadata.yaml never written: the
    files in their numbered order."""
    epochs = walk_epochs(60)
    (tmp_path / "split").mkdir()
    for n, part in enumerate((epochs[:5], epochs[5:10], epochs[10:60])):
        name = (2, 10, 11)[n]  # 10 and 11 after 2: numbered order, not the names' text order
        mcap = write_range_bag(tmp_path / f"b{n}", "mcap", part)
        mcap.rename(tmp_path / "split" / f"walk_{name}.mcap")
    info = RangeLogInfo("split")
    got = list(read_range_log(str(tmp_path / "split"), info))
    assert [e.ranges for e in got] == [r for _, _, r in epochs]
    assert info.notes == ["the bag directory has no metadata.yaml (a recording that ended in a crash?): read its "
                          ".mcap file(s) instead: walk_2.mcap, walk_10.mcap, walk_11.mcap"]
    assert not info.mcap.truncated
    (tmp_path / "logs").mkdir()  # a folder of uwb's own MCAP logs is no bag: a directory, as before
    (tmp_path / "logs" / "walk.mcap").write_bytes((SAMPLES / "sim" / "walk.mcap").read_bytes())
    with pytest.raises(UwbError, match="is a directory, not a file"):
        list(read_range_log(str(tmp_path / "logs")))


def test_a_ros1_bag_never_indexed_is_read_whole(ros1_bag, tmp_path) -> None:
    """A recorder killed between chunks: every chunk there, the header's index position still 0."""
    path, whole = ros1_bag
    data = bytearray(path.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at:at + 8] = bytes(8)
    unindexed = tmp_path / "walk.bag"
    unindexed.write_bytes(bytes(data))
    info = RangeLogInfo(str(unindexed))
    assert _ranges(unindexed, info) == whole and info.mcap.truncated
    proc = run_uwb("info", "-", "--json", input=bytes(data))  # `rosbag record`'s walk.bag.active: any name, stdin
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["epochs"] == 200 and summary["truncated"] and summary["format"] == "ros1"
    assert any(CUT in w and "(600 messages kept" in w for w in summary["warnings"]), summary["warnings"]


def test_a_ros1_bag_whose_first_chunk_is_damaged(ros1_bag, tmp_path) -> None:
    """The first chunk holds every connection record (ROS 1 writes one once): zeroed, the later chunks' messages are
    counted as orphans (before: dropped unsaid, 0 kept and "no topic of a known range type"); the bag's index at the
    end, when it is there, gives the connections back and every later chunk is read."""
    from uwbcli.io.rangelog import no_epochs_reason

    data = _compressed_bag(tmp_path / "walk.bag").read_bytes()
    first = data.index(b"op=\x05")
    for name, end in (("cut", len(data) * 3 // 4), ("indexed", len(data) - 10)):
        broken = bytearray(data[:end])
        broken[first + 200: first + 260] = bytes(60)
        (tmp_path / name).write_bytes(bytes(broken))
    whole_cut = _ranges(_write(tmp_path / "c.bag", data[:len(data) * 3 // 4]))
    info = RangeLogInfo("cut")
    assert _ranges(tmp_path / "cut", info) == []
    [damage, orphans] = info.damage_warnings()
    lost = int(damage.split("skipped, ")[1].split()[0])
    assert orphans.endswith(f"/cut: {len(whole_cut) - lost} messages on channels whose channel record was lost in "
                            "the damage: skipped")
    assert no_epochs_reason(info).startswith(f"1 damaged chunk(s) skipped, {len(whole_cut) - lost} later messages ")
    info = RangeLogInfo("indexed")
    kept = _ranges(tmp_path / "indexed", info)
    assert kept == ros1_bag[1][lost:] and info.mcap.orphans == 0
    assert "lost (" in info.damage_warnings()[0] and "a connection lost with it" not in info.damage_warnings()[0]


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


def test_the_ros1_first_pass_opens_only_the_chunks_with_new_connections(tmp_path, monkeypatch) -> None:
    """The connection records are found by opening only the chunks whose index data names a connection not yet known
    (here the first: every connection starts there) and one without index data (the last before the cut); before:
    every chunk was decompressed twice (2.5 s of 6.0 s on a 9.8 MB bz2 bag)."""
    from rosbags.rosbag1.reader import decompressors

    from uwbcli.io.mcap_state import McapReadState
    from uwbcli.io.rosbag_cut import CutRos1Reader

    data = _compressed_bag(tmp_path / "walk.bag").read_bytes()
    cut = _write(tmp_path / "cut.bag", data[:len(data) * 3 // 4])
    expected = len(_ranges(cut))
    opened = []
    monkeypatch.setitem(decompressors, "bz2", lambda raw, bz2=decompressors["bz2"]: opened.append(1) or bz2(raw))
    state = McapReadState()
    reader = CutRos1Reader(cut, "cut.bag", state)
    first = len(opened)
    assert sorted(c.topic for c in reader.connections) == [f"/uwb/range_A{i}" for i in range(3)]
    assert sum(1 for _ in reader.messages(reader.connections)) == expected
    assert first <= 2 and len(opened) - first == state.chunks > 5


def test_a_bag_directory_names_its_cut_and_damaged_file(bag, whole, tmp_path) -> None:
    """In a directory of several .mcap files the cut line and the damage line name the file (before: only the
    directory, and a byte offset of one of its files)."""
    data = next(bag.glob("*.mcap")).read_bytes()
    cut = bytearray(data[:len(data) * 2 // 3])
    second = data.index(b"\x06", data.index(b"\x06", 200) + 1000)  # inside the first chunk's data: damaged
    cut[second: second + 40] = bytes(40)
    (tmp_path / "split").mkdir()
    write_range_bag(tmp_path / "b0", "mcap", walk_epochs(5)).rename(tmp_path / "split" / "walk_0.mcap")
    (tmp_path / "split" / "walk_1.mcap").write_bytes(bytes(cut))
    info = RangeLogInfo("split")
    assert _ranges(tmp_path / "split", info)
    [line] = [w for w in info.warnings() if CUT in w]
    assert line.startswith(f"{tmp_path / 'split'}: {CUT} {info.mcap.cut_at} of walk_1.mcap (a crash or a cut "
                           "pipe)"), line
    damage = info.mcap.warnings()
    assert damage and all(re.match(r"damaged (chunk \d+|record) at byte \d+ of walk_1\.mcap[ :]", d) for d in damage)


def test_a_folder_of_separate_recordings_is_no_bag(tmp_path) -> None:
    """run_a.mcap and run_b.mcap without metadata.yaml are two recordings, not one bag split in files: refused as a
    directory (before: joined into one, only a note and a backward-time-jump warning); a folder named like an .mcap
    is no file of the bag (before: opened first, the directory refused)."""
    (tmp_path / "runs").mkdir()
    for name, part in (("run_a", walk_epochs(5)), ("run_b", walk_epochs(8))):
        write_range_bag(tmp_path / name, "mcap", part).rename(tmp_path / "runs" / f"{name}.mcap")
    with pytest.raises(UwbError, match="is a directory, not a file"):
        list(read_range_log(str(tmp_path / "runs")))
    (tmp_path / "one").mkdir()
    (tmp_path / "one" / "a.mcap").mkdir()
    write_range_bag(tmp_path / "w", "mcap", walk_epochs(5)).rename(tmp_path / "one" / "walk_0.mcap")
    assert len(list(read_range_log(str(tmp_path / "one")))) == 5


def test_a_cut_ros2_mcap_is_read_twice(bag, whole, tmp_path, monkeypatch) -> None:
    """A first pass (topics, definitions, the cut: no decoding) and the messages' (before: four, the first pass made
    again by is_cut_mcap and by the cut reader)."""
    from uwbcli.io import mcap_read

    data = next(bag.glob("*.mcap")).read_bytes()
    cut = _write(tmp_path / "cut.mcap", data[:len(data) * 2 // 3])
    passes, real = [], mcap_read._batches
    monkeypatch.setattr(mcap_read, "_batches", lambda *a, **k: passes.append(1) or real(*a, **k))
    info = RangeLogInfo("cut")
    got = _ranges(cut, info)
    assert got and got == whole[:len(got)] and info.mcap.truncated and len(passes) == 2
    (tmp_path / "dir").mkdir()  # a bag directory, its file cut: the cut reader's own first pass, the messages'
    (tmp_path / "dir" / "metadata.yaml").write_text((bag / "metadata.yaml").read_text())
    (tmp_path / "dir" / "walk.mcap").write_bytes(cut.read_bytes())
    passes.clear()
    assert _ranges(tmp_path / "dir") == got and len(passes) == 2
