"""`uwb localize --live`: the track served over Foxglove's WebSocket protocol while the file is written; rows
flushed one by one when the input is a stream (a pipe, a FIFO)."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import threading
import time

import pytest

from tests.conftest import SAMPLES, uwb_executable

SIM = SAMPLES / "sim"
pytest.importorskip("foxglove")
ws_client = pytest.importorskip("websockets.sync.client")
from websockets.exceptions import WebSocketException  # noqa: E402  (after the skip: websockets is there)


def connect(port: int, deadline: float):
    """A WebSocket client on the live view, retried until the server is up (bounded by ``deadline``)."""
    while True:
        try:
            return ws_client.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1",
                                                                             "foxglove.websocket.v1"],
                                     open_timeout=5)
        except (OSError, TimeoutError, WebSocketException):  # not up yet, or still starting its handshake
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def test_live_view_serves_poses_while_the_input_is_open(tmp_path):
    lines = (SIM / "walk.csv").read_text().splitlines(keepends=True)
    out = tmp_path / "track.csv"
    # port 0: the server takes a free one and says which (no race with another process for a port picked here)
    proc = subprocess.Popen([uwb_executable(), "localize", "-", "--site", str(SIM / "site.json"), "--algo", "ekf-c",
                             "--live", "127.0.0.1:0", "-o", str(out)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 180  # generous: a loaded machine starts Python slowly
    fed = 21
    started = b""
    try:
        while b"live view on ws://" not in started:  # the start line, before any row is read
            line = proc.stderr.readline()
            assert line, f"uwb localize --live ended early: {started!r}"
            started += line
        port = int(started.split(b"live view on ws://127.0.0.1:")[1].split()[0])
        proc.stdin.write("".join(lines[:fed]).encode())  # header + 20 epochs: the channels exist
        proc.stdin.flush()
        with connect(port, deadline) as ws:
            channels: dict[str, int] = {}
            while "/uwb/pose/T0" not in channels:
                message = ws.recv(timeout=max(1.0, deadline - time.monotonic()))
                if isinstance(message, str):
                    doc = json.loads(message)
                    if doc.get("op") == "advertise":
                        channels.update({c["topic"]: c["id"] for c in doc["channels"]})
            assert {"/uwb/anchors", "/uwb/track", "/uwb/ranges"} <= set(channels)
            subscribe = {"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channels["/uwb/pose/T0"]}]}
            ws.send(json.dumps(subscribe))
            poses = []
            stop = threading.Event()
            more = []

            def feed() -> None:  # more epochs, slowly, until the client has its poses (the subscription may lag)
                for line in lines[fed:]:
                    if stop.is_set():
                        return
                    proc.stdin.write(line.encode())
                    proc.stdin.flush()
                    more.append(line)
                    time.sleep(0.05)

            feeder = threading.Thread(target=feed, daemon=True)
            feeder.start()
            sent = [7]
            try:
                while len(poses) < 3:
                    try:
                        message = ws.recv(timeout=5.0)
                    except TimeoutError:  # once seen on a loaded machine: the subscription was never served
                        assert time.monotonic() < deadline and feeder.is_alive(), \
                            f"no pose in {len(more)} epochs after subscribing ({len(sent)} subscription(s))"
                        sent.append(sent[-1] + 1)  # a client's retry of its subscription
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": sent[-1], "channelId": channels["/uwb/pose/T0"]}]}))
                        continue
                    if isinstance(message, bytes) and message[0] == 1:  # MessageData: op, subscription, time, payload
                        subscription, log_time = struct.unpack_from("<IQ", message, 1)
                        assert subscription in sent and log_time > 1.7e18  # the rows' Unix times, in ns
                        poses.append(json.loads(message[13:]))
            finally:
                stop.set()
                feeder.join(timeout=30)
        assert poses[0]["frame_id"] == "uwb" and set(poses[0]["pose"]["position"]) == {"x", "y", "z"}
        assert 0 < poses[0]["pose"]["position"]["x"] < 20
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    err = proc.stderr.read()
    assert proc.returncode == 0, err
    rows = out.read_text().splitlines()
    assert len(rows) == fed + len(more), err  # the file is still written: the header and a row per epoch
    assert b"uwb: localize ekf-c:" in err


def test_live_without_the_extra_is_one_clear_line(uwb, tmp_path):
    """A `foxglove` that cannot be imported (first on the path) gives the extra's install line, exit 1."""
    shadow = tmp_path / "shadow" / "foxglove"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('not installed')\n")
    r = uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ils", "--live", "0",
            env={"PYTHONPATH": str(shadow.parent)})
    assert r.returncode == 1
    assert r.stderr.decode().strip() == ("uwb: error: --live needs the 'live' extra: pip install 'uwbcli[live]'")


@pytest.mark.parametrize("address", ["localhost:http", "70000", ":"])
def test_a_bad_live_address_is_a_usage_error(uwb, address):
    r = uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ils", "--live", address)
    assert r.returncode == 2 and b"--live" in r.stderr


def test_rows_from_a_fifo_come_out_before_it_is_closed(tmp_path):
    """A FIFO named as LOG is a stream: each row is flushed at once (| tail -f style readers see it)."""
    fifo = tmp_path / "ranges.fifo"
    os.mkfifo(fifo)
    lines = (SIM / "walk.csv").read_text().splitlines(keepends=True)
    proc = subprocess.Popen([uwb_executable(), "localize", str(fifo), "--site", str(SIM / "site.json"), "--algo",
                             "ekf"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        with open(fifo, "w") as writer:
            writer.write("".join(lines[:6]))
            writer.flush()
            got = [proc.stdout.readline() for _ in range(3)]  # header + 2 rows, the FIFO still open
            assert got[0].startswith(b"t,tag,x,y") and got[2].count(b",") == 8
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == 0
