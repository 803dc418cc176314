"""The recording loop on `loop://` (the real pyserial path) and on fake sources: what lands in the MCAP."""

from __future__ import annotations

import io
import threading
import time

import pytest

from uwbcli.io.devices import format_report, make_parser
from uwbcli.io.mcap_io import McapReadState, iter_mcap_messages
from uwbcli.io.rangelog_write import McapRangeLogWriter
from uwbcli.io.schemas import TOPIC_ANCHOR_RANGES, TOPIC_DEVICE_LOG, TOPIC_RANGES, TOPIC_RAW_RANGES
from uwbcli.record import METADATA_NAME, Recorder, RecordOptions, SerialSource, SourceLost, StreamSource


def lines(n: int, start_seq: int = 0, tag: int = 0, first: int = 0) -> bytes:
    """n mc+mr report pairs of one board; ``first`` = index of the first (NRANGES and tick go on from it)."""
    return b"".join(format_report("mc", [1000 + i, 2000, 3000, None], nranges=first + i, seq=start_seq + i,
                                  tick=100 * (first + i), tag=tag)
                    + format_report("mr", [900 + i, 1900, 2900, None], nranges=first + i, seq=start_seq + i,
                                    tag=tag) for i in range(n))


def read_back(buf: io.BytesIO) -> tuple[dict, McapReadState]:
    state = McapReadState()
    topics: dict[str, list] = {}
    for m in iter_mcap_messages(io.BytesIO(buf.getvalue()), "test", state):
        topics.setdefault(m.topic, []).append(m)
    return topics, state


def test_loop_url_records_with_host_time():
    src = SerialSource("loop://", timeout=0.02)
    src.open()
    data = b"\x00\xffgarbage\r\n" + lines(5) + format_report("ma", [None, 6000, 7000, 5000], nranges=9, seq=1,
                                                            tick=900)
    for k in range(0, len(data), 17):  # the board's USB transfers split lines anywhere
        src.port.write(data[k:k + 17])
    buf = io.BytesIO()
    rec = Recorder(src, make_parser("trek1000"), McapRangeLogWriter(buf), RecordOptions(count=5))
    before = time.time()
    stats = rec.run()
    rec.finish({"baud": 115200})
    after = time.time()
    topics, state = read_back(buf)
    assert state.complete and not state.truncated
    epochs = [m.message for m in topics[TOPIC_RANGES]]
    assert len(epochs) == 5 and all(before <= e["t"] <= after for e in epochs)
    assert epochs[0]["raw"].startswith("mc 07 000003e8") and epochs[0]["device"]["seq"] == 0
    m0 = topics[TOPIC_RANGES][0]
    assert m0.log_time_ns == pytest.approx(epochs[0]["t"] * 1e9, abs=1e3)
    assert len(topics[TOPIC_RAW_RANGES]) == 5
    assert topics[TOPIC_DEVICE_LOG][0].message["message"] == "\x00\\xffgarbage"  # kept verbatim
    assert topics[TOPIC_DEVICE_LOG][0].schema_name == "foxglove.Log"
    meta = state.metadata[METADATA_NAME]
    assert meta["epochs"] == "5" and meta["mode"] == "live" and meta["baud"] == "115200"
    assert meta["stop_reason"] == "count" and stats.total_epochs == 5
    assert "5 epochs (T0 5)" in stats.summary()


def test_anchor_ranges_point_label_tag_filter():
    data = lines(4, tag=0) + lines(3, tag=1, first=4) + format_report("ma", [None, 6000, 7000, 5000], nranges=1, seq=1)
    buf = io.BytesIO()
    rec = Recorder(StreamSource(io.BytesIO(data), "cap"), make_parser("trek1000"), McapRangeLogWriter(buf),
                   RecordOptions(point="P03", tag="T1"))
    stats = rec.run()
    rec.finish()
    topics, state = read_back(buf)
    epochs = [m.message for m in topics[TOPIC_RANGES]]
    assert [e["tag"] for e in epochs] == ["T1"] * 3 and {e["point"] for e in epochs} == {"P03"}
    assert topics[TOPIC_ANCHOR_RANGES][0].message["ranges"] == {"A0-A1": 6.0, "A0-A2": 7.0, "A1-A2": 5.0}
    assert stats.filtered == 4 and state.metadata[METADATA_NAME]["filtered_epochs"] == "4"
    assert [e["t"] for e in epochs] == pytest.approx([0.4, 0.5, 0.6])  # capture: tick time base


def test_capture_duration_limit():
    buf = io.BytesIO()
    rec = Recorder(StreamSource(io.BytesIO(lines(30)), "cap"), make_parser("trek1000", start=50.0),
                   McapRangeLogWriter(buf), RecordOptions(duration=1.0))
    stats = rec.run()
    rec.finish()
    assert stats.total_epochs == 11 and stats.stop_reason == "duration"  # t = 50.0 .. 51.0
    assert stats.first_t == 50.0


class FlakySource:
    """A port that delivers one chunk, vanishes for two open attempts, then comes back."""

    live = True
    finished = False
    name = "fake"

    def __init__(self, chunks: list[bytes], fail_opens: int = 2) -> None:
        self.chunks = list(chunks)
        self.fail_opens = fail_opens
        self.opens = 0
        self.lost_once = False

    def open(self) -> None:
        self.opens += 1
        if self.fail_opens > 0:
            self.fail_opens -= 1
            raise SourceLost("no such device")

    def read(self) -> bytes:
        if not self.lost_once and len(self.chunks) == 1:
            self.lost_once = True
            raise SourceLost("device reports readiness to read but returned no data")
        if self.chunks:
            return self.chunks.pop(0)
        time.sleep(0.01)
        return b""

    def close(self) -> None:
        pass


def test_reconnect_with_backoff_records_the_gap():
    src = FlakySource([lines(3) + b"mc 07 0000", lines(3, start_seq=3, first=3)])
    buf = io.BytesIO()
    opts = RecordOptions(count=6, backoff_initial=0.05, backoff_max=0.1, status_interval=0.01)
    seen = []
    rec = Recorder(src, make_parser("trek1000"), McapRangeLogWriter(buf), opts, on_status=seen.append)
    stats = rec.run()
    rec.finish()
    assert stats.disconnects == 1 and stats.reconnects == 1 and src.opens == 3 and stats.gap_s > 0.1
    assert any(not s.connected for s in seen)
    topics, state = read_back(buf)
    assert len(topics[TOPIC_RANGES]) == 6
    logs = [m.message for m in topics[TOPIC_DEVICE_LOG]]
    assert [m["reason"] if "reason" in m else m["name"] for m in logs] == \
        ["trek1000/truncated", "uwb.record", "uwb.record"]
    assert logs[0]["message"] == "mc 07 0000"  # the line cut by the unplug is kept
    assert logs[1]["message"].startswith("port lost") and logs[2]["message"].startswith("port reopened")
    assert state.metadata[METADATA_NAME]["reconnects"] == "1"


def test_stop_event_and_periodic_flush():
    r, w = __import__("os").pipe()
    import os

    stream = os.fdopen(r, "rb", buffering=0)
    out = io.BytesIO()
    rec = Recorder(StreamSource(stream, "pipe"), make_parser("trek1000"), McapRangeLogWriter(out),
                   RecordOptions(flush_interval=0.1))
    stop = threading.Event()
    thread = threading.Thread(target=rec.run, args=(stop,))
    thread.start()
    os.write(w, lines(3))
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline:  # flushed within about a flush interval, while still running
        topics, state = read_back(out)
        if len(topics.get(TOPIC_RANGES, [])) == 3:
            break
        time.sleep(0.05)
    assert len(topics[TOPIC_RANGES]) == 3 and not state.complete
    stop.set()
    thread.join(3)
    rec.finish()
    os.close(w)
    assert read_back(out)[1].complete


def test_garbage_is_stored_within_a_budget_and_counted():
    """Issue 14 item 9: 1 MB/s of noise grew the MCAP by 1.65 MB/s (every noise line on /uwb/device_log)."""
    import random

    from uwbcli.record.session import GARBAGE_BURST_BYTES

    rnd = random.Random(3)
    noise = b"".join(bytes(rnd.choice(b"qwertyuiopzxcv 0123") for _ in range(100)) + b"\r\n"
                     for _ in range(20_000))  # 2 MB of lines that are no report
    data = lines(5) + noise + lines(5, start_seq=5, first=5)
    buf = io.BytesIO()
    rec = Recorder(StreamSource(io.BytesIO(data), "cap"), make_parser("trek1000"), McapRangeLogWriter(buf))
    stats = rec.run()
    rec.finish()
    assert len(buf.getvalue()) < 2 * GARBAGE_BURST_BYTES + 100_000
    topics, state = read_back(buf)
    assert len(topics[TOPIC_RANGES]) == 10
    kept = len(topics[TOPIC_DEVICE_LOG])
    assert 0 < kept < 20_000 and stats.device_log_dropped == 20_000 - kept
    assert f"{stats.device_log_dropped} device log lines not stored" in stats.summary()
    assert state.metadata[METADATA_NAME]["device_log_dropped"] == str(stats.device_log_dropped)
    assert "log lines not stored" in rec.status().line("cap")
