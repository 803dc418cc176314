"""``McapTrackWriter.write_block`` (issue 18, contract item 2, MCAP half) writes byte for byte what ``write(row)``
for each row gives: every message (track, pose, path, ellipse, anchors), log time, channel, sequence, chunk
boundary, index and summary; on real tracks of several methods and on made-up blocks with NaN rows, several
tags, JSON-escaped status text, time going back, and values the row path refuses (the same error then)."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import SAMPLES, examples, run_uwb
from uwbcli.errors import UwbError
from uwbcli.io.mcap_io import iter_mcap_messages
from uwbcli.io.site import read_site
from uwbcli.io.track import WRITE_BLOCK_ROWS, block_rows, read_track
from uwbcli.io.track_mcap import McapTrackWriter

SITE = read_site(str(SAMPLES / "sim" / "site.json"))
COLUMNS = ["t", "tag", "x", "y", "vx", "vy", "bias", "sx", "sy", "status"]


def _rows_bytes(columns: list[str], rows: list[dict], chunk_size: int | None = None, z: float | None = None,
                foxglove: bool = True) -> bytes:
    out = io.BytesIO()
    writer = McapTrackWriter(out, SITE, columns, z, foxglove=foxglove)
    if chunk_size:
        _small_chunks(writer, chunk_size)
    for row in rows:
        writer.write(row)
    writer.finish()
    return out.getvalue()


def _refuse(row: dict) -> None:
    raise AssertionError("a plain block went row by row")


def _block_bytes(columns: list[str], block: dict, sizes: list[int], chunk_size: int | None = None,
                 z: float | None = None, plain: bool = True, foxglove: bool = True) -> bytes:
    out = io.BytesIO()
    writer = McapTrackWriter(out, SITE, columns, z, foxglove=foxglove)
    if plain:
        writer.write = _refuse  # type: ignore[method-assign]  # the block path, not the per-row fallback
    if chunk_size:
        _small_chunks(writer, chunk_size)
    n, start, k = len(block["t"]), 0, 0
    while start < n:
        stop = min(n, start + sizes[k % len(sizes)])
        writer.write_block({c: v[start:stop] for c, v in block.items()})
        start, k = stop, k + 1
    writer.finish()
    return out.getvalue()


def _small_chunks(writer: McapTrackWriter, chunk_size: int) -> None:
    """Chunks of ``chunk_size`` bytes (uwb writes 256 KiB ones) so that a test crosses many chunk ends."""
    from uwbcli.io.mcap_write_fast import _message_adder, _records_adder

    inner = writer.mcap._writer
    inner._Writer__chunk_size = chunk_size  # type: ignore[attr-defined]
    writer.mcap._add_message = _message_adder(inner)
    writer.mcap._add_records = _records_adder(inner)


def _track(tmp_path, algo: str, *args: str):
    out = tmp_path / f"{algo}.csv"
    r = run_uwb("localize", str(SAMPLES / "sim" / "walk.csv"), "--site", str(SAMPLES / "sim" / "site.json"),
                "--algo", algo, *args, "-o", str(out))
    assert r.returncode == 0, r.stderr
    return read_track(str(out))


@pytest.mark.parametrize("algo,args", [("ekf-c", ()), ("ckf-c", ()), ("ils", ()), ("ekf-ec", ()),
                                       ("ekf", ("--gate", "3"))])
def test_real_tracks_block_bytes_equal_row_bytes(tmp_path, algo, args):
    track = _track(tmp_path, algo, *args)
    rows = list(track.rows())
    want = _rows_bytes(track.columns, rows)
    assert len(rows) == 600 and len(want) > 10_000
    for sizes in ([600], [1], [7, 64, 300], [4096]):
        assert _block_bytes(track.columns, track.data, sizes) == want, sizes
    assert _block_bytes(track.columns, track.data, [50], chunk_size=3000) == _rows_bytes(track.columns, rows, 3000)


def _block(n: int, seed: int, tags: list[str], nan_share: float, t_back: bool) -> dict:
    rng = np.random.default_rng(seed)
    t = 1.7e9 + np.cumsum(rng.uniform(0.0, 0.2, n))
    if t_back and n > 3:
        t[n // 2:] -= 5.0  # time goes back: log times stay at the last one
    block: dict = {"t": t, "tag": [tags[i % len(tags)] for i in rng.integers(0, len(tags), n)]}
    for c in ("x", "y", "vx", "vy", "bias", "sx", "sy"):
        values = rng.normal(0, 3, n) if c != "vx" else rng.normal(0, 0.04, n)  # some too slow for a heading
        values[rng.random(n) < nan_share] = math.nan
        block[c] = values
    block["vx"][rng.random(n) < 0.05] = math.inf
    block["sx"] = np.abs(block["sx"])
    block["sy"] = np.abs(block["sy"])
    block["status"] = [("ok", 'a "quoted" \u00e9t\u00e9 status', "lost\n")[i] for i in rng.integers(0, 3, n)]
    return block


@given(n=st.integers(1, 400), seed=st.integers(0, 2**32 - 1), ntags=st.integers(1, 4),
       nan_share=st.sampled_from([0.0, 0.1, 0.6, 1.0]), t_back=st.booleans(),
       sizes=st.lists(st.integers(1, 200), min_size=1, max_size=4), chunk_size=st.sampled_from([None, 2000]),
       columns=st.sampled_from([COLUMNS, ["t", "tag", "x", "y", "status"], ["t", "tag", "x", "y", "sx", "sy"],
                                ["t", "tag", "x", "y", "vx", "vy", "bias_A0"]]),
       z=st.sampled_from([None, 1.25]), foxglove=st.booleans())
@examples(60)
def test_made_up_blocks(n, seed, ntags, nan_share, t_back, sizes, chunk_size, columns, z, foxglove):
    """(``foxglove=False``, ``uwb localize --no-foxglove``: the track alone, block and rows alike.)"""
    block = _block(n, seed, ["T0", "T1", "tag.2", "T_3"][:ntags], nan_share, t_back)
    block = {c: block.get(c, np.full(n, 0.5)) for c in columns}
    rows = list(block_rows(block))
    assert (_block_bytes(columns, block, sizes, chunk_size, z, foxglove=foxglove)
            == _rows_bytes(columns, rows, chunk_size, z, foxglove))


def test_a_block_longer_than_a_slice_is_the_same_bytes_as_blocks_of_a_slice_or_less():
    """A block over WRITE_BLOCK_ROWS (a whole log's, --smooth) is written a slice at a time: the bytes of the
    same rows written in smaller blocks (which the tests above hold to the rows' bytes), chunk ends crossed."""
    n = WRITE_BLOCK_ROWS + 5
    block = _block(n, 3, ["T0", "T1"], 0.1, True)
    assert _block_bytes(COLUMNS, block, [n], 20_000) == _block_bytes(COLUMNS, block, [1000, 3000], 20_000)


def test_the_messages_are_the_scene():
    block = _block(300, 1, ["T0", "T1"], 0.1, False)
    data = _block_bytes(COLUMNS, block, [128])
    topics = [m.topic for m in iter_mcap_messages(io.BytesIO(data), "b")]
    assert topics[0] == "/uwb/anchors" and topics[1] == "/uwb/track"
    assert topics.count("/uwb/track") == 300
    assert {"/uwb/pose/T0", "/uwb/pose/T1", "/uwb/path/T0", "/uwb/uncertainty/T1"} <= set(topics)


def test_without_foxglove_the_track_alone():
    """``foxglove=False``: one channel, /uwb/track, its messages (data, times, sequence) those of the full file."""
    from mcap.reader import make_reader

    block = _block(300, 1, ["T0", "T1"], 0.1, False)

    def track(data: bytes) -> tuple[set, list]:
        read = list(make_reader(io.BytesIO(data), validate_crcs=True).iter_messages(log_time_order=False))
        return ({c.topic for _, c, _ in read},
                [(m.data, m.log_time, m.sequence) for _, c, m in read if c.topic == "/uwb/track"])

    alone, full = track(_block_bytes(COLUMNS, block, [128], foxglove=False)), track(_block_bytes(COLUMNS, block, [128]))
    assert alone[0] == {"/uwb/track"} and len(full[0]) > 4
    assert alone[1] == full[1] and len(alone[1]) == 300


@pytest.mark.parametrize("what", ["huge sigma", "nan time", "huge time"])
def test_rows_write_refuses_come_out_the_same(what):
    block = _block(40, 2, ["T0"], 0.0, False)
    if what == "huge sigma":
        block["sx"][25] = 1e308  # its ellipse, 2e308 m, is no JSON number
    elif what == "nan time":
        block["t"][25] = math.nan
    else:
        block["t"][25:] = 1e19  # past 2^63 ns: the row path's own checks
    rows = list(block_rows(block))

    def outcome(write) -> tuple[str, bytes]:
        out = io.BytesIO()
        writer = McapTrackWriter(out, SITE, COLUMNS)
        try:
            write(writer)
        except (UwbError, ValueError) as err:
            return f"{type(err).__name__}: {err}", out.getvalue()
        writer.finish()
        return "", out.getvalue()

    by_rows = outcome(lambda w: [w.write(r) for r in rows])
    by_block = outcome(lambda w: w.write_block(block))
    assert by_rows == by_block
    assert by_rows[0] or what == "huge time"


def test_live_writer_flushes_row_by_row(tmp_path):
    block = _block(50, 3, ["T0"], 0.0, False)
    out = io.BytesIO()
    writer = McapTrackWriter(out, SITE, COLUMNS, flush_interval_s=0.0)  # a flush after every row
    writer.write_block(block)
    assert len(out.getvalue()) > 50 * 300  # every row's messages are out already, chunk by chunk


def test_headings_of_signed_zero_and_slow_tags():
    """atan2(-0.0, 1.0) is -0.0, whose pose quaternion z is -0.0 (not the 0.0 of a tag without heading)."""
    n = 8
    block = {"t": 100.0 + np.arange(n) / 10, "tag": ["T0"] * n, "x": np.full(n, 1.0), "y": np.full(n, 2.0),
             "vx": np.array([1.0, 1.0, 0.0, 0.01, -1.0, -1.0, 0.0, math.nan]),
             "vy": np.array([-0.0, 0.0, 0.0, 0.01, 0.0, -0.0, -0.0, 1.0])}
    columns = list(block)
    data = _block_bytes(columns, block, [n])
    assert data == _rows_bytes(columns, list(block_rows(block)))
    poses = [m.message for m in iter_mcap_messages(io.BytesIO(data), "b") if m.topic == "/uwb/pose/T0"]
    assert math.copysign(1.0, poses[0]["pose"]["orientation"]["z"]) == -1.0


def test_path_points_at_signed_zeros():
    """0.0 and -0.0 are equal floats with different JSON: a path segment keeps each point's own."""
    n = 40
    x = np.where(np.arange(n) % 3 == 0, -0.0, 0.0)
    block = {"t": 100.0 + np.arange(n) / 10, "tag": ["T0"] * n, "x": x, "y": -x, "status": ["ok"] * n}
    columns = list(block)
    data = _block_bytes(columns, block, [n])
    assert data == _rows_bytes(columns, list(block_rows(block)))
    segments = [m.message for m in iter_mcap_messages(io.BytesIO(data), "b") if m.topic == "/uwb/path/T0"]
    points = [p for s in segments for p in s["entities"][0]["lines"][0]["points"]]
    assert len(segments) >= 3 and {math.copysign(1.0, p["x"]) for p in points} == {1.0, -1.0}


def test_headings_at_the_speed_threshold():
    """A fix has a heading when math.hypot(vx, vy) > 0.05: speeds at 0.05 and one ulp either side, where numpy's
    hypot may round otherwise, and huge and infinite velocities, come out as the row path gives them."""
    rng = np.random.default_rng(5)
    angle = rng.uniform(-math.pi, math.pi, 300)
    speed = np.repeat([0.05, np.nextafter(0.05, 1), np.nextafter(0.05, 0)], 100)
    vx, vy = speed * np.cos(angle), speed * np.sin(angle)
    vx[:4], vy[:4] = [0.03, 1e308, math.inf, 0.05], [0.04, 1e308, 1.0, 0.0]
    n = len(vx)
    block = {"t": 100.0 + np.arange(n) / 10, "tag": ["T0"] * n, "x": np.full(n, 1.0), "y": np.full(n, 2.0),
             "vx": vx, "vy": vy}
    columns = list(block)
    data = _block_bytes(columns, block, [n])
    assert data == _rows_bytes(columns, list(block_rows(block)))
    heading = [math.hypot(a, b) > 0.05 for a, b in zip(vx[4:].tolist(), vy[4:].tolist())]
    assert 0 < sum(heading) < len(heading)
