"""`uwb record` as a real process: a fake EVK1000 on a pseudo-terminal, signals, a TCP port that drops,
capture files of each format, stdin, and a recorded file through `uwb localize`."""

from __future__ import annotations

import importlib.util
import io
import os
import select
import signal
import socket
import subprocess
import threading
import time
import tty
from pathlib import Path

import pytest

from tests.conftest import SAMPLES, run_uwb, uwb_executable
from uwbcli.io.devices import format_report
from uwbcli.io.mcap_io import McapReadState, iter_mcap_messages
from uwbcli.io.rangelog import RangeLogInfo, iter_mcap_epochs, read_range_log
from uwbcli.io.schemas import TOPIC_ANCHOR_RANGES, TOPIC_DEVICE_LOG, TOPIC_RANGES, TOPIC_RAW_RANGES

CAPTURES = SAMPLES / "captures"
MC = b"mc 07 000004b0 000008e5 00000854 00000000 2cef 15 00af89a4 t0:0\r\n"
MR = b"mr 07 000003d4 00000827 0000078c 00000000 2cef 15 40514051 t0:0\r\n"


def reports(n: int, first: int = 0) -> bytes:
    """n mc+mr pairs from a tag board T0 (seq, NRANGES and tick going on from ``first``)."""
    return b"".join(format_report("mc", [1000 + i, 2000 + i, 3000, 4000], nranges=0x2CF0 + i, seq=(0x16 + i) & 0xFF,
                                  tick=0x00AF8A08 + 100 * i)
                    + format_report("mr", [900 + i, 1900, 2900, 3900], nranges=0x2CF0 + i, seq=(0x16 + i) & 0xFF)
                    for i in range(first, first + n))


def read_mcap(path: Path) -> tuple[dict[str, list], McapReadState]:
    state = McapReadState()
    topics: dict[str, list] = {}
    with open(path, "rb") as f:
        for m in iter_mcap_messages(f, str(path), state):
            topics.setdefault(m.topic, []).append(m.message)
    return topics, state


class FakeBoard:
    """An EVK1000 on a pseudo-terminal: the test writes the firmware's bytes into the master side."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def write(self, data: bytes, piece: int = 0) -> None:
        if not piece:
            os.write(self.master, data)
            return
        for k in range(0, len(data), piece):  # the board's USB transfers split lines anywhere
            os.write(self.master, data[k:k + piece])

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


@pytest.fixture
def board():
    b = FakeBoard()
    yield b
    b.close()


def start_record(*args: str) -> subprocess.Popen:
    """Start `uwb record ARGS` and wait for its start line (the port is open from then on)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.Popen([uwb_executable(), "record", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env)
    ready, _, _ = select.select([proc.stderr], [], [], 10)
    line = proc.stderr.readline() if ready else b""
    if b"reading" not in line:
        proc.kill()
        pytest.fail(f"uwb record did not start: {line!r} {proc.stderr.read()!r}")
    return proc


def stop(proc: subprocess.Popen, sig: int) -> tuple[int, str]:
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return proc.returncode, err.decode()


def test_pty_split_lines_garbage_and_sigint(board, tmp_path):
    out = tmp_path / "walk.mcap"
    proc = start_record("--port", board.path, "-o", str(out))
    board.write(MC[25:] + b"\x00\xff\x13" + MC + MR + b"T0001a2b3 0001a2c0 time 00af2ee0 00af2ef4\r\n", piece=7)
    board.write(reports(20), piece=13)
    time.sleep(0.4)
    rc, err = stop(proc, signal.SIGINT)
    assert rc == 0, err
    assert "21 epochs (T0 21)" in err and "1 bad lines" in err
    topics, state = read_mcap(out)
    assert state.complete and not state.truncated
    epochs = topics[TOPIC_RANGES]
    assert len(epochs) == 21 and len(topics[TOPIC_RAW_RANGES]) == 21
    assert epochs[0]["raw"] == MC.decode().strip() and epochs[0]["ranges"] == {"A0": 1.2, "A1": 2.277, "A2": 2.132}
    assert abs(epochs[0]["t"] - time.time()) < 60  # host receive time, Unix seconds
    assert epochs[0]["device"]["role"] == "tag" and epochs[0]["device"]["tick_ms"] == 0x00AF89A4
    logs = [m["name"] for m in topics[TOPIC_DEVICE_LOG]]
    assert logs == ["trek1000/truncated", "trek1000/garbage", "trek1000/stray"]
    meta = state.metadata["uwb.record"]
    assert meta["epochs"] == "21" and meta["stop_reason"] == "stopped" and meta["port"] == board.path
    assert meta["device.truncated"] == "1" and meta["device.stray_lines"] == "1"


def test_anchor_board_records_every_tag_and_ma(board, tmp_path):
    out = tmp_path / "a0.mcap"
    proc = start_record("--port", board.path, "-o", str(out))
    data = b"".join(format_report("mc", [1000, 2000, 3000, 4000], nranges=10 + i, seq=i // 3, tick=1000 + 30 * i,
                                  role="a", tag=i % 3, anchor=0) for i in range(9))
    data += b"ma 0e 00000000 000006d9 0000069c 0000026b 6cbd 51 00a0641e a0:0\r\n"
    board.write(data, piece=30)
    time.sleep(0.4)
    rc, err = stop(proc, signal.SIGTERM)
    assert rc == 0, err
    topics, state = read_mcap(out)
    assert [e["tag"] for e in topics[TOPIC_RANGES]] == ["T0", "T1", "T2"] * 3
    assert topics[TOPIC_ANCHOR_RANGES][0]["ranges"] == {"A0-A1": 1.753, "A0-A2": 1.692, "A1-A2": 0.619}
    assert state.complete


def test_sigkill_keeps_everything_up_to_the_last_flush(board, tmp_path):
    out = tmp_path / "killed.mcap"
    proc = start_record("--port", board.path, "-o", str(out))
    board.write(reports(10), piece=50)
    time.sleep(0.6)
    board.write(reports(10, first=10), piece=50)
    time.sleep(1.8)  # at least one flush (about once a second) after the last line
    proc.kill()
    proc.wait(5)
    info = RangeLogInfo(str(out))
    epochs = list(read_range_log(str(out), info))
    assert info.mcap.truncated or not info.mcap.complete
    assert [e.device["seq"] for e in epochs] == [(0x16 + i) & 0xFF for i in range(20)]


def test_sigterm_with_output_on_a_pipe_is_live(board, tmp_path):
    """`-o -`: MCAP chunks reach the pipe about once a second, before the recorder stops."""
    proc = start_record("--port", board.path, "-o", "-")
    board.write(reports(5))
    got = b""
    deadline = time.monotonic() + 4
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            got += os.read(proc.stdout.fileno(), 1 << 16)
            if len(list(iter_mcap_epochs(io.BytesIO(got), "pipe"))) == 5:
                break
    else:
        pytest.fail("no epochs came through the pipe while recording")
    proc.send_signal(signal.SIGTERM)
    rest, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    state = McapReadState()
    msgs = list(iter_mcap_messages(io.BytesIO(got + rest), "pipe", state))
    assert state.complete and sum(m.topic == TOPIC_RANGES for m in msgs) == 5


def test_socket_port_that_drops_is_reopened(tmp_path):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(2)
    port = server.getsockname()[1]
    out = tmp_path / "net.mcap"

    def serve() -> None:
        for batch in (reports(5), reports(5, first=5)):
            conn, _ = server.accept()
            time.sleep(0.2)
            conn.sendall(batch + b"mc 07 0000")  # unplugged in the middle of a line
            time.sleep(0.3)
            conn.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    proc = start_record("--port", f"socket://127.0.0.1:{port}", "-o", str(out))
    thread.join(10)
    time.sleep(0.3)
    rc, err = stop(proc, signal.SIGINT)
    server.close()
    assert rc == 0, err
    topics, state = read_mcap(out)
    assert len(topics[TOPIC_RANGES]) == 10
    messages = [m["message"] for m in topics[TOPIC_DEVICE_LOG]]
    assert any(m.startswith("port lost") for m in messages) and any(m.startswith("port reopened") for m in messages)
    assert messages.count("mc 07 0000") == 2  # both cut lines kept, counted as truncated
    meta = state.metadata["uwb.record"]
    assert meta["reconnects"] == "1" and int(meta["disconnects"]) >= 2


@pytest.mark.parametrize("name, fmt, epochs", [
    ("trek1000_tag_t0.txt", "trek1000", 199),
    ("trek1000_anchor_a0.txt", "trek1000", 120),
    ("20170412_101500RTLS_log.txt", "rtls", 200),
    ("dwm1001_lec.txt", "dwm1001", 199),
])
def test_capture_files_are_detected_and_recorded(tmp_path, name, fmt, epochs):
    out = tmp_path / "cap.mcap"
    r = run_uwb("record", "--input", CAPTURES / name, "-o", out, timeout=30)
    assert r.returncode == 0, r.stderr
    assert f"({fmt})" in r.stderr.decode()
    topics, state = read_mcap(out)
    assert len(topics[TOPIC_RANGES]) == epochs and state.metadata["uwb.record"]["format"] == fmt
    if fmt == "rtls":
        assert topics[TOPIC_RANGES][0]["t"] == pytest.approx(1491992100.6)  # 2017-04-12 10:15:00.6 UTC


def test_stdin_options_and_format_override(tmp_path):
    out = tmp_path / "cal.mcap"
    data = (CAPTURES / "trek1000_tag_t0.txt").read_bytes()
    r = run_uwb("record", "--input", "-", "-o", out, "--point", "P03", "--count", "7", "--start",
                "2024-05-01T12:00:00Z", input=data, timeout=30)
    assert r.returncode == 0, r.stderr
    topics, _ = read_mcap(out)
    epochs = topics[TOPIC_RANGES]
    assert len(epochs) == 7 and {e["point"] for e in epochs} == {"P03"}
    assert epochs[0]["t"] == pytest.approx(1714564800.0) and epochs[1]["t"] == pytest.approx(1714564800.1)
    # --force: an existing recording is replaced only when asked (issue 14 item 6)
    r = run_uwb("record", "--input", "-", "-o", out, "--force", "--format", "rtls", input=data, timeout=30)
    # issue 13 item 8: no epoch is exit 1 with the reason, and the earlier recording is left alone
    assert r.returncode == 1 and "0 epochs" in r.stderr.decode() and b"pass --format trek1000" in r.stderr
    assert len(read_mcap(out)[0][TOPIC_RANGES]) == 7
    r = run_uwb("record", "--input", "-", "-o", out, "--force", input=b"hello\nworld\n", timeout=30)
    assert r.returncode == 1 and b"pass --format" in r.stderr


def test_usage_errors_and_list_ports(tmp_path):
    r = run_uwb("record", "-o", tmp_path / "x.mcap")
    assert r.returncode == 2
    r = run_uwb("record", "--port", "/dev/does-not-exist", "-o", tmp_path / "x.mcap")
    assert r.returncode == 1 and r.stderr.startswith(b"uwb: error: /dev/does-not-exist: cannot open the port")
    r = run_uwb("record", "--list-ports")
    assert r.returncode == 0 and b"serial port(s)" in r.stderr
    for row in r.stdout.decode().splitlines():
        assert len(row.split("\t")) == 4


def test_recorded_file_localizes_end_to_end(tmp_path):
    if importlib.util.find_spec("uwbcli.localize") is None:
        pytest.skip("uwb localize is not there yet")
    rec = tmp_path / "rec.mcap"
    assert run_uwb("record", "--input", CAPTURES / "trek1000_tag_t0.txt", "-o", rec).returncode == 0
    r = run_uwb("localize", rec, "--site", CAPTURES / "site.json", "--algo", "ils", "-o", "-", timeout=60)
    assert r.returncode == 0, r.stderr
    rows = r.stdout.decode().splitlines()
    assert rows[0].startswith("t,tag,x,y") and len(rows) == 1 + 199
    header = rows[0].split(",")
    first = dict(zip(header, rows[1].split(",")))
    assert abs(float(first["x"]) - 1.0) < 0.3 and abs(float(first["y"]) - 1.0) < 0.3  # the walk starts at (1, 1)


# --------------------------------------------------------------------------- other loggers (issue 16)


def test_record_a_trek1000_lab_loggers_table_with_its_date(tmp_path: Path) -> None:
    import datetime as dt

    out = tmp_path / "lab.mcap"
    done = run_uwb("record", "--input", SAMPLES / "captures" / "trek1000_lab.tsv", "--date", "2024-05-02", "-o", out)
    assert done.returncode == 0, done.stderr
    assert b"(table)" in done.stderr and b"198 epochs" in done.stderr
    rows = run_uwb("convert", out, "-o", "-", "--format", "csv").stdout.decode().splitlines()
    t = [float(r.split(",")[0]) for r in rows[1:]]
    midnight = dt.datetime(2024, 5, 3, tzinfo=dt.timezone.utc).timestamp()  # 23:59:50 + 20 s: past midnight
    assert t[0] == pytest.approx(midnight - 10.0) and t[-1] > midnight and all(b > a for a, b in zip(t, t[1:]))


def test_record_a_ros_driver_text_log_is_the_same_as_the_serial_capture(tmp_path: Path) -> None:
    ros, serial = tmp_path / "ros.csv", tmp_path / "serial.csv"
    captures = SAMPLES / "captures"
    for src, dst in ((captures / "ros_driver.txt", ros), (captures / "trek1000_tag_t0.txt", serial)):
        assert run_uwb("record", "--input", src, "-o", dst.with_suffix(".mcap")).returncode == 0
        run_uwb("convert", dst.with_suffix(".mcap"), "-o", dst)
    def rows(path: Path) -> list[str]:
        return [",".join(r.split(",")[:6]) for r in path.read_text().splitlines()]  # t, tag, A0..A3 (not raw)

    # the ROS log holds the capture's complete mc lines: every epoch but the serial capture's merged one
    got, want = rows(ros), rows(serial)
    assert len(got) == len(want) - 1 and set(got) <= set(want)


def test_record_names_what_unsupported_lines_look_like(tmp_path: Path) -> None:
    ia = tmp_path / "evk.txt"
    ia.write_text("ia255f t1620 00000428 0000039c 081a 4045 4045 a\nia255f t1620 0000042c 000003a0 081b 4045 4045 a\n")
    done = run_uwb("record", "--input", ia, "-o", tmp_path / "x.mcap")
    assert done.returncode == 1
    assert b"looks like EVK1000 ia/ta lines" in done.stderr and len(done.stderr.splitlines()) == 1
    bad = tmp_path / "bad.tsv"
    bad.write_text("1.5\tT0\tabc\n")
    done = run_uwb("record", "--input", bad, "--format", "table", "--columns", "time,tag,A0", "--time-format", "s",
                   "-o", tmp_path / "y.mcap")
    assert done.returncode == 1
    assert done.stderr.decode().strip().splitlines()[-1].endswith(
        "line 1, field A0: 'abc' is not a finite number; " + str(tmp_path / "y.mcap") + " not written")
    done = run_uwb("record", "--input", bad, "--format", "table", "--columns", "tag,A0", "-o", tmp_path / "z.mcap")
    assert done.returncode == 1 and b"--columns: no time column" in done.stderr
