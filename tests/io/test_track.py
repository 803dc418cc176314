"""Track CSV and MCAP: write, read back, NaN handling, Foxglove topics, writing MCAP to a pipe."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.io.mcap_io import iter_mcap_messages
from uwbcli.io.streams import TellingWriter
from uwbcli.io.track import WRITE_BLOCK_ROWS, CsvTrackWriter, block_rows, read_track
from uwbcli.io.track_mcap import McapTrackWriter
from uwbcli.model import Site

COLUMNS = ["t", "tag", "x", "y", "vx", "vy", "bias", "sx", "sy", "status"]
SITE = Site({"A0": (0.0, 0.0, 2.0), "A1": (10.0, 0.0, 2.0), "A2": (5.0, 8.0, 2.0)}, tag_height=1.0)


def rows():
    nan = float("nan")
    return [
        {"t": 1765584000.123456, "tag": "T0", "x": nan, "y": nan, "vx": nan, "vy": nan, "bias": nan,
         "sx": nan, "sy": nan, "status": "waiting_for_fix"},
        {"t": 1765584000.2, "tag": "T0", "x": 1.25, "y": -3.5, "vx": 0.5, "vy": 0.5, "bias": 0.4123456,
         "sx": 0.1, "sy": 0.2, "status": "ok"},
        {"t": 1765584000.3, "tag": "T1", "x": 2.0, "y": 3.0, "vx": 0.0, "vy": 0.0, "bias": 0.3,
         "sx": 0.1, "sy": 0.2, "status": "ok"},
    ]


def test_csv_round_trip(tmp_path):
    path = tmp_path / "track.csv"
    with open(path, "w", newline="") as f:
        w = CsvTrackWriter(f, COLUMNS)
        for r in rows():
            w.write(r)
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(COLUMNS)
    assert lines[1] == "1765584000.123456,T0,,,,,,,,waiting_for_fix"
    track = read_track(str(path))
    assert track.columns == COLUMNS and len(track) == 3
    assert track.data["t"][0] == 1765584000.123456  # t keeps full precision
    assert math.isnan(track.data["x"][0])
    assert track.data["bias"][1] == pytest.approx(0.412346, abs=1e-9)
    assert track.data["status"] == ["waiting_for_fix", "ok", "ok"]


class Pipe(io.RawIOBase):
    """A write-only stream that cannot seek or tell, like a pipe."""

    def __init__(self):
        self.data = bytearray()

    def writable(self):
        return True

    def write(self, b):
        self.data += b
        return len(b)

    def tell(self):
        raise OSError(29, "Illegal seek")


def test_mcap_to_a_pipe_with_foxglove_topics(tmp_path):
    pipe = Pipe()
    w = McapTrackWriter(TellingWriter(pipe), SITE, COLUMNS, flush_interval_s=0.0)
    for r in rows():
        w.write(r)
    w.finish()
    msgs = list(iter_mcap_messages(io.BytesIO(bytes(pipe.data)), "pipe"))
    topics = [m.topic for m in msgs]
    assert topics.count("/uwb/anchors") == 1 and topics[0] == "/uwb/anchors"
    assert topics.count("/uwb/track") == 3  # no pose without a fix; one pose topic per tag
    assert topics.count("/uwb/pose/T0") == 1 and topics.count("/uwb/pose/T1") == 1
    track = [m for m in msgs if m.topic == "/uwb/track"]
    assert track[0].schema_name == "uwb.TrackPoint" and track[0].message["x"] is None
    pose = next(m for m in msgs if m.topic == "/uwb/pose/T0")
    assert pose.schema_name == "foxglove.PoseInFrame" and pose.message["frame_id"] == "uwb"
    assert pose.message["timestamp"] == {"sec": 1765584000, "nsec": 200000000}
    assert pose.message["pose"]["position"] == {"x": 1.25, "y": -3.5, "z": 1.0}
    scene = msgs[0].message["entities"][0]
    assert msgs[0].schema_name == "foxglove.SceneUpdate" and len(scene["spheres"]) == 3
    path = tmp_path / "t.mcap"
    path.write_bytes(bytes(pipe.data))
    back = read_track(str(path))
    assert back.columns == COLUMNS and back.data["tag"] == ["T0", "T0", "T1"]
    np.testing.assert_allclose(back.data["x"][1:], [1.25, 2.0])
    json.dumps(track[1].message)


_TEXTS = ["T0", "T1", "tag,with comma", 'say "hi"', "line\nbreak", "", "ok", "suspect", "a\rb"]


def _odd_block(seed: int, n: int, odd: float, columns: list[str]) -> dict:
    """A block of ``n`` rows of ``columns``, a share ``odd`` of its cells odd (see the test below)."""
    rng = np.random.default_rng(seed)
    block: dict = {}
    for c in columns:
        if c in ("tag", "status"):
            block[c] = [_TEXTS[k] if rng.random() < odd else ("T0" if c == "tag" else "ok")
                        for k in rng.integers(0, len(_TEXTS), n)]
        else:
            values = rng.normal(0, 10.0 ** rng.integers(-3, 10), n)
            if c == "rejected":
                values = np.floor(np.abs(values))
            if rng.random() < 0.5:  # values of few decimals (what the text builder takes), or halves of them
                values = np.round(values, int(rng.integers(0, 8))) + rng.choice([0.0, 5e-7, -5e-7, 1e-12], n)
            special = rng.random(n) < odd
            values[special] = rng.choice([np.nan, np.inf, -np.inf, -0.0, 0.1, 1e300, 999999.9999996, 999999.9999994,
                                          -1e-7, 2.0 ** 32, 4294967295.999999, 1e-5, 0.5e-6], int(special.sum()))
            if c == "t":
                values = np.where(np.isfinite(values), values, 1.5)  # t is always a time
                if rng.random() < 0.5:
                    values = np.round(1.7e9 + np.abs(values), int(rng.integers(0, 7)))
            elif c == "rejected":  # a count: whole or none
                values = np.where(np.isinf(values), np.nan, np.floor(np.abs(values)))
            block[c] = values
    return block


@examples(80)
@given(st.integers(0, 2**16), st.integers(0, 60), st.floats(0.0, 0.6), st.lists(st.integers(1, 25), max_size=5),
       st.sampled_from([["t", "tag", "x", "y", "status"], COLUMNS, ["t", "tag", "x", "y", "rejected", "status"],
                        ["t", "tag", "x", "y"]]))
def test_write_block_is_byte_for_byte_write_of_each_row(seed, n, odd, cuts, columns):
    """CsvTrackWriter.write_block (blocks cut anywhere) == write(row) for each row in order: with NaN rows and
    cells, inf, text needing quotes (commas, quotes, line breaks), empty text, negative zero, whole numbers."""
    block = _odd_block(seed, n, odd, columns)
    chunked = io.StringIO()
    writer = CsvTrackWriter(chunked, columns)
    start = 0
    for cut in cuts + [n]:
        end = min(n, start + cut)
        writer.write_block({c: v[start:end] for c, v in block.items()})
        start = end
    assert chunked.getvalue() == _rows_text(columns, block)


def _rows_text(columns: list[str], block: dict) -> str:
    out = io.StringIO()
    writer = CsvTrackWriter(out, columns)
    for row in block_rows(block):
        writer.write(row)
    return out.getvalue()


def test_a_block_longer_than_a_slice_is_written_in_slices_byte_for_byte():
    """A block over WRITE_BLOCK_ROWS (a whole log's, --smooth) is written a slice at a time (its text built for
    a slice's rows at most): the same bytes as write(row) of each row, odd rows on both sides of a slice edge."""
    n = 2 * WRITE_BLOCK_ROWS + 7
    block = _odd_block(7, n, 0.05, COLUMNS)
    edge = WRITE_BLOCK_ROWS
    block["x"][edge - 1:edge + 1] = np.nan
    block["status"][edge - 1] = "tag,with comma"
    out = io.StringIO()
    CsvTrackWriter(out, COLUMNS).write_block(block)
    assert out.getvalue() == _rows_text(COLUMNS, block) and out.getvalue().count("\n") > n


def test_write_block_of_the_sample_rows_reads_back():
    block = {c: [r[c] for r in rows()] for c in COLUMNS}
    block = {c: v if c in ("tag", "status") else np.array(v, dtype=float) for c, v in block.items()}
    out = io.StringIO()
    CsvTrackWriter(out, COLUMNS).write_block(block)
    lines = out.getvalue().splitlines()
    assert lines[1] == "1765584000.123456,T0,,,,,,,,waiting_for_fix"
    assert lines[2] == "1765584000.2,T0,1.250000,-3.500000,0.500000,0.500000,0.412346,0.100000,0.200000,ok"


@examples(60)
@given(st.integers(0, 2**16), st.integers(1, 300), st.integers(0, 6))
def test_the_text_builder_makes_every_row_of_few_decimals_as_the_row_writer(seed, n, places):
    """track_text.block_cells on finite values of at most 6 decimals and times of a 10 Hz log: every row built
    (else write_block's equality with write would say little about it), each the line write(row) gives."""
    from uwbcli.io import track_text

    rng = np.random.default_rng(seed)
    block: dict = {"t": np.round(1.7e9 + np.cumsum(rng.uniform(0.05, 0.15, n)), rng.integers(0, 7)), "tag": ["T0"] * n}
    for c in COLUMNS[2:-1]:
        block[c] = np.round(rng.normal(0, 10.0 ** rng.integers(-2, 4), n), places)
    block["status"] = [("ok", "suspect", "waiting_for_fix")[k] for k in rng.integers(0, 3, n)]
    kinds = [(c, "text" if c in ("tag", "status") else "time" if c == "t" else "fixed") for c in COLUMNS]
    chars, exact = track_text.block_cells(block, kinds)
    assert exact.all()
    out = io.StringIO()
    writer = CsvTrackWriter(out, COLUMNS)
    for row in block_rows(block):
        writer.write(row)
    want = out.getvalue().splitlines(keepends=True)[1:]
    for i in np.flatnonzero(exact).tolist():
        assert track_text.block_text(chars[i:i + 1]) == want[i]


def test_small_times_keep_repr_exponent():
    """repr writes times below 1e-4 with an exponent (1e-05); the text builder leaves them to the row writer
    (found by the hypothesis test above: a block's t = 1e-05 was written 0.00001)."""
    from uwbcli.io import track_text

    t = np.array([0.0, -0.0, 1e-05, 9.9e-05, 0.0001, 2.5, 1765584000.1])
    chars = np.zeros((len(t), track_text.TIME_WIDTH), np.uint8)
    exact = track_text.time_repr(chars, t)
    assert exact.tolist() == [True, True, False, False, True, True, True]
    for i in np.flatnonzero(exact).tolist():
        assert track_text.block_text(chars[i:i + 1]) == repr(float(t[i]))
