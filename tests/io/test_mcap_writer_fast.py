"""The MCAP writer's fast message path writes the very bytes mcap's own ``Writer.add_message`` writes."""

from __future__ import annotations

import io

import pytest

from uwbcli.io.mcap_io import McapJsonWriter, iter_mcap_messages
from uwbcli.io.schemas import RANGES_SCHEMA_NAME, TRACK_SCHEMA_NAME


def _write(fast: bool, chunk_size: int, compress: bool) -> bytes:
    out = io.BytesIO()
    writer = McapJsonWriter(out, chunk_size=chunk_size, compress=compress, fast=fast)
    for k in range(700):
        t_ns = 1_700_000_000_000_000_000 + k * 100_000_000 - (3_000_000_000 if k == 300 else 0)  # one back in time
        writer.write("/uwb/ranges", RANGES_SCHEMA_NAME, {"t": t_ns / 1e9, "tag": f"T{k % 3}",
                                                          "ranges": {"A0": 1.0 + k / 7, "A1": 2.5}},
                     log_time_ns=t_ns)
        if k % 2:
            writer.write("/uwb/track", TRACK_SCHEMA_NAME, {"t": t_ns / 1e9, "tag": "T0", "x": k * 0.1, "y": None,
                                                          "status": "ok"}, log_time_ns=t_ns, publish_time_ns=t_ns + 5)
        if k in (10, 450):
            writer.flush()
        if k == 200:
            writer.metadata("note", {"k": k, "text": "mid-log"})
    writer.finish()
    return out.getvalue()


@pytest.mark.parametrize("chunk_size,compress", [(256 * 1024, True), (2000, True), (2000, False)])
def test_fast_path_bytes_equal_mcaps_writer(chunk_size, compress):
    fast, plain = _write(True, chunk_size, compress), _write(False, chunk_size, compress)
    assert fast == plain
    messages = list(iter_mcap_messages(io.BytesIO(fast), "fast.mcap"))
    assert len(messages) == 700 + 350 and messages[2].message["x"] == pytest.approx(0.1)
