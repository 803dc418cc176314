"""Where an MCAP track run's CPU goes, per epoch, in this process (issue 18: MCAP in/out against CSV in/out),
and the floor of MCAP out: the record framing and zstd of the very message bytes only.

    python benchmarks/mcap_split.py --log /tmp/uwbperf/hour          # walk.mcap, walk.csv (made if missing), site.json

One ekf-c run of the log (compiled when numba is installed, a first run fills its cache) gives the track's
blocks; then, each the minimum CPU of ``--repeat`` runs:

* read: ``read_range_chunks`` of the MCAP and of the CSV log (MCAP: the JSON decode of its chunks apart);
* localize: the blocks from the CSV log minus its read;
* write, CSV: ``CsvTrackWriter.write_block``; MCAP: ``McapTrackWriter.write_block`` + ``finish`` in full, and
  its parts: the block's message bytes (every topic's JSON text joined into the block's body, no MCAP record),
  the records of those same bytes (``McapJsonWriter.write_body``: record heads, message indexes, chunks: zstd
  and CRC, summary), zstd of
  the same chunks alone, and the floats' JSON texts alone (``json_number_bytes`` of the 12 floats an epoch
  writes).

Numbers are printed, never asserted.
"""

from __future__ import annotations

import argparse
import functools
import io
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from uwbcli.cli.main import one_blas_thread  # noqa: E402

one_blas_thread()

from kernels import best as least_cpu  # noqa: E402  # benchmarks/kernels.py, beside this file

best = functools.partial(least_cpu, warmup=False)  # the least CPU seconds of `repeat` calls, no warm-up call


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=Path, required=True, help="a folder with walk.mcap and site.json")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    import numpy as np
    import zstandard

    from uwbcli.algorithms import Tuning
    from uwbcli.io import mcap_chunks
    from uwbcli.io.mcap_io import McapJsonWriter, json_number_bytes
    from uwbcli.io.mcap_write_fast import ZSTD_LEVEL
    from uwbcli.io.rangelog import read_range_chunks
    from uwbcli.io.site import read_site
    from uwbcli.io.track import CsvTrackWriter
    from uwbcli.io.track_mcap import McapTrackWriter
    from uwbcli.localize.run import LocalizeRun

    d = args.log
    if not (d / "walk.csv").exists():
        subprocess.run([sys.executable, "-m", "uwbcli.cli.main", "convert", str(d / "walk.mcap"), "-o",
                        str(d / "walk.csv")], check=True)
    site = read_site(str(d / "site.json"))

    def localize(fmt: str) -> LocalizeRun:
        loc = LocalizeRun(site, "ekf-c", Tuning())
        loc.blocks_list = list(loc.blocks(str(d / f"walk.{fmt}")))  # type: ignore[attr-defined]
        return loc

    loc = localize("mcap")  # numba's cache, the page cache
    blocks = loc.blocks_list  # type: ignore[attr-defined]
    n = sum(len(b["t"]) for b in blocks)
    us = 1e6 / n
    rows: list[tuple[str, float]] = []
    r = args.repeat
    read = {fmt: best(lambda fmt=fmt: sum(1 for _ in read_range_chunks(str(d / f"walk.{fmt}"))), r) for fmt in
            ("csv", "mcap")}
    payloads = [b for b in mcap_chunks.iter_mcap_payloads(open(d / "walk.mcap", "rb"), "walk.mcap",
                                                          mcap_chunks.McapReadState(), ("/uwb/ranges",))]
    rows += [("read CSV (read_range_chunks)", read["csv"]), ("read MCAP (read_range_chunks)", read["mcap"]),
             ("  of which the JSON decode", best(lambda: [mcap_chunks.decode_payloads(b, "x") for b in payloads], r)),
             ("localize ekf-c (blocks from CSV - read)", best(lambda: localize("csv"), max(1, r // 2)) - read["csv"])]

    def csv_write() -> None:
        writer = CsvTrackWriter(io.StringIO(), loc.columns)
        for b in blocks:
            writer.write_block(b)
        writer.finish()

    def mcap_write(keep: list | None = None, messages_only: bool = False, **options: Any) -> bytes:
        out = io.BytesIO()
        writer = McapTrackWriter(out, site, loc.columns, loc.tag_height, **options)
        if messages_only:  # no record written; write_body's arguments kept in ``keep`` if given, else dropped
            # as the writer drops each block's body (kept, each run's 40 MB is new memory: +0.3 us an epoch)
            writer.mcap.write_body = (lambda *m: None) if keep is None else lambda *m: keep.append(m)  # type: ignore[method-assign]
        for b in blocks:
            writer.write_block(b)
        if not messages_only:
            writer.finish()
        return out.getvalue()

    kept: list = []
    mcap_write(kept, messages_only=True)
    messages = sum(len(m[1]) for m in kept)
    raw = sum(int(m[3].sum()) for m in kept)

    def records() -> bytes:
        out = io.BytesIO()
        writer = McapJsonWriter(out)
        for m in kept:
            writer.write_body(*m)  # its record heads written over the last ones: the same bytes
        writer.finish()
        return out.getvalue()

    data = records()
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    chunks = [zstandard.decompress(c.data, max_output_size=c.uncompressed_size)
              for c in StreamReader(io.BytesIO(data), emit_chunks=True).records if isinstance(c, Chunk)]
    compress = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
    floats = [np.asarray(b[c], dtype=float) for b in blocks for c in ("t", "x", "y", "vx", "vy", "bias", "sx", "sy")]
    floats += [2 * f for b in blocks for f in (np.asarray(b["sx"]), np.asarray(b["sy"]))]
    floats += [np.sin(np.asarray(b["vx"])) for b in blocks for _ in range(2)]  # stand-ins for the heading's z, w
    rows += [("write CSV (CsvTrackWriter.write_block)", best(csv_write, r)),
             ("write MCAP (McapTrackWriter.write_block + finish)", best(mcap_write, r)),
             ("  the same, --no-foxglove", best(lambda: mcap_write(foxglove=False), r)),
             ("  the same, --no-foxglove --mcap-compression none",
              best(lambda: mcap_write(foxglove=False, compression="none"), r)),
             ("  the messages' bytes only (every topic's JSON)", best(lambda: mcap_write(messages_only=True), r)),
             ("  the records of those bytes (framing, indexes, zstd, CRC)", best(records, r)),
             (f"    zstd level {ZSTD_LEVEL} of the same chunks alone", best(lambda: [compress(c) for c in chunks], r)),
             ("  the 12 floats' JSON texts alone (json_number_bytes)",
              best(lambda: [json_number_bytes(f) for f in floats], r))]
    print(f"mcap_split: {d}, {n} epochs, ekf-c; MCAP out {messages / n:.2f} messages, {raw / n:.0f} bytes an epoch "
          f"before zstd, {len(data) / n:.0f} after (file); CPU us per epoch, least of {r}:")
    for name, seconds in rows:
        print(f"  {name:58s} {seconds * us:7.2f}")
    cost = dict(rows)
    csv = cost["read CSV (read_range_chunks)"] + cost["write CSV (CsvTrackWriter.write_block)"]
    csv += cost["localize ekf-c (blocks from CSV - read)"]
    mcap_in = csv - cost["read CSV (read_range_chunks)"] + cost["read MCAP (read_range_chunks)"]
    print(f"these parts summed, over CSV in / CSV out ({csv * us:.2f} us an epoch; issue 18: <= 1.3):")
    for name, write in (("MCAP in / CSV out", cost["write CSV (CsvTrackWriter.write_block)"]),
                        ("MCAP in / out", cost["write MCAP (McapTrackWriter.write_block + finish)"]),
                        ("  --no-foxglove", cost["  the same, --no-foxglove"]),
                        ("  --no-foxglove --mcap-compression none",
                         cost["  the same, --no-foxglove --mcap-compression none"])):
        total = mcap_in - cost["write CSV (CsvTrackWriter.write_block)"] + write
        print(f"  {name:58s} {total / csv:7.2f}")


if __name__ == "__main__":
    main()
