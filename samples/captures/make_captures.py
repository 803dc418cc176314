"""Regenerate the sample captures in this folder (deterministic): python samples/captures/make_captures.py

Synthesized to match each device's format byte for byte (layouts in uwbcli/io/devices/), with the
pitfalls real captures have: a truncated first line, binary bytes, a stray status line, a dropped
report (RSEQ gap), an ``ffffffff`` range, the shell echo and a merged line.

- trek1000_tag_t0.txt       EVK1000 tag T0 (``t0:0``): mc + mr lines, 10 Hz, 20 s walk round the room
- trek1000_anchor_a0.txt    EVK1000 anchor A0 (``aT:0``): mc lines of tags T0 and T1, ma lines, a board reset
- 20170412_101500RTLS_log.txt   DecaRangeRTLS PC-app log of the same walk (T0), header with binary bytes
- dwm1001_lec.txt           DWM1001 tag ``lec`` output, anchors 0C2B 1A2B 5C01 9D44
- site.json, site_dwm1001.json, truth_t0.csv   the room (anchors A0..A3 at the corners) and the walk
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

from uwbcli.io.devices import format_report

HERE = Path(__file__).resolve().parent
ANCHORS = {"A0": (0.0, 0.0), "A1": (6.0, 0.0), "A2": (6.0, 5.0), "A3": (0.0, 5.0)}
DWM_IDS = {"A0": "0C2B", "A1": "1A2B", "A2": "5C01", "A3": "9D44"}
RATE_HZ = 10
SECONDS = 20
BIAS_M = 0.12


def walk(t: float) -> tuple[float, float]:
    """A loop round a 4 m x 3 m rectangle at 0.7 m/s, starting at (1, 1)."""
    corners = [(1.0, 1.0), (5.0, 1.0), (5.0, 4.0), (1.0, 4.0)]
    perimeter = 14.0
    s = (0.7 * t) % perimeter
    for (x0, y0), (x1, y1) in zip(corners, corners[1:] + corners[:1]):
        leg = math.hypot(x1 - x0, y1 - y0)
        if s <= leg:
            f = s / leg
            return x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        s -= leg
    return corners[0]


def ranges_mm(rng: random.Random, xy: tuple[float, float], bias: float = BIAS_M) -> list[int]:
    return [int(round(1000 * (math.hypot(xy[0] - ax, xy[1] - ay) + bias + rng.gauss(0, 0.03))))
            for ax, ay in ANCHORS.values()]


def trek_tag(rng: random.Random) -> bytes:
    out = bytearray(b"4 00000000 2cef 15 00af89a4 t0:0\r\n")  # the first line after opening: cut
    tick, nranges = 0x00af0000, 0x2c00
    for k in range(RATE_HZ * SECONDS):
        t = k / RATE_HZ
        seq = (0x10 + k) & 0xFF
        r = ranges_mm(rng, walk(t))
        raw = [v - 220 for v in r]
        nranges = (nranges + 4) & 0xFFFF
        if k == 57:
            continue  # a report dropped while USB was busy: an RSEQ gap
        if k == 91:
            out += format_report("mc", [r[0], 0xFFFFFFFF, r[2], r[3]], nranges=nranges, seq=seq,
                                 tick=tick + 100 * k, mask=0x0F)
        else:
            out += format_report("mc", r, nranges=nranges, seq=seq, tick=tick + 100 * k)
        out += format_report("mr", raw, nranges=nranges, seq=seq)
        if k == 120:
            out += b"T0001a2b3 0001a2c0 time 00af2ee0 00af2ef4\r\n"  # a delayed transmit failed
        if k == 150:
            out += b"\x00\xff\x13"  # binary bytes before a report
    return bytes(out)


def trek_anchor(rng: random.Random) -> bytes:
    out = bytearray(b"\x00\x00\x7f")
    tick, nranges = 0x00210000, 0x0100
    seqs = {0: 0xF0, 1: 0x30}
    for k in range(60):
        if k == 40:  # the board is reset: NRANGES and the tick restart from zero
            tick, nranges = 0x0000_0400 - 100 * k, 0
        for tag, offset in ((0, (0.0, 0.0)), (1, (0.5, -0.4))):
            x, y = walk(k / RATE_HZ)
            r = ranges_mm(rng, (x + offset[0], y + offset[1]))
            nranges = (nranges + 4) & 0xFFFF
            seqs[tag] = (seqs[tag] + 1) & 0xFF  # wraps at 255
            out += format_report("mc", r, nranges=nranges, seq=seqs[tag], tick=tick + 100 * k + 20 * tag,
                                 role="a", tag=tag, anchor=0)
        if k % 10 == 0:
            aa = [None, 6000 + rng.randint(-30, 30), 7810 + rng.randint(-30, 30), 5000 + rng.randint(-30, 30)]
            out += format_report("ma", aa, nranges=nranges, seq=k // 10, tick=tick + 100 * k + 50)
    return bytes(out)


def rtls_log(rng: random.Random) -> bytes:
    start = 10 * 3600 + 15 * 60  # 10:15:00 on 2017-04-12, as in the file name
    lines = [b"T:101500012:DecaRangeRTLS:LogFile:\x01\x9c\x00\xfe:Conf:Tag0:1:Chan2"]
    for name, (x, y) in ANCHORS.items():
        lines.append(f"T:101500013:AP:{name[1]}:{x:.2f}:{y:.2f}:2.00".encode())
    seq, nranges = 200, 3000
    for k in range(RATE_HZ * SECONDS):
        tod = start + 0.5 + k / RATE_HZ
        hh, rem = divmod(tod, 3600)
        mm, ss = divmod(rem, 60)
        stamp = f"{int(hh):02d}{int(mm):02d}{int(ss):02d}{int(round((ss % 1) * 1000)) % 1000:03d}"
        seq = (seq + 1) & 0xFF
        nranges += 4
        r = ranges_mm(rng, walk(k / RATE_HZ))
        for aid, value in enumerate(r):
            lines.append(f"T:{stamp}:RR:0:{aid}:{value + 80}:{value}:{seq}:{nranges}".encode())
        if k % 10 == 9:
            x, y = walk(k / RATE_HZ)
            lines.append(f"T:{stamp}:LE:0:{k}:{seq}:[{x:.2f},{y:.2f},0.00]:{r[0]}:{r[1]}:{r[2]}:{r[3]}".encode())
    return b"\r\n".join(lines) + b"\r\n"


def dwm_lec(rng: random.Random) -> bytes:
    out = bytearray(b"@\x01\x05\x00\r\ndwm> lec\r\n")
    for k in range(RATE_HZ * SECONDS):
        x, y = walk(k / RATE_HZ)
        r = ranges_mm(rng, (x, y), bias=0.05)
        parts = [f"DIST,{len(ANCHORS)}"]
        for i, (name, (ax, ay)) in enumerate(ANCHORS.items()):
            parts.append(f"AN{i},{DWM_IDS[name]},{ax:.2f},{ay:.2f},2.00,{r[i] / 1000:.2f}")
        parts.append(f"POS,{x:.2f},{y:.2f},0.90,{rng.randint(40, 90)}")
        line = ",".join(parts).encode()
        if k == 33:
            out += line  # two records merged on one line (no CRLF between them)
            continue
        if k == 80:
            out += b"le" + line[:40] + b"\r\n"  # a fragment after the shell echo
            continue
        out += line + b"\r\n"
    return bytes(out)


LAB_START_S = 23 * 3600 + 59 * 60 + 50  # 23:59:50: the lab log crosses midnight
LAB_STALE = (100, 130, 2)  # epochs 100..129: the logger repeats A2's range of epoch 99 (an anchor gone quiet)


def _mc_lines(capture: bytes) -> list[list[str]]:
    """The complete ``mc`` reports of a TREK1000 capture, as their 10 fields."""
    out = []
    for raw in capture.split(b"\n"):
        fields = raw.decode("ascii", "replace").strip().split(" ")
        if len(fields) == 10 and fields[0] == "mc" and all(c in "0123456789abcdef" for c in "".join(fields[1:9])):
            out.append(fields)
    return out


def lab_table(capture: bytes) -> bytes:
    """A TREK1000 lab logger's table of the tag capture: ``HHMMSSmmm<TAB>tag<TAB>r0..r3`` in mm (0 = none), time
    of day from the board's tick, with a stale run (``LAB_STALE``)."""
    rows = []
    reports = _mc_lines(capture)
    tick0 = int(reports[0][8], 16)
    first, end, anchor = LAB_STALE
    held = 0
    for k, f in enumerate(reports):
        mask = int(f[1], 16)
        r = [int(f[2 + j], 16) if mask >> j & 1 and f[2 + j] != "ffffffff" else 0 for j in range(4)]
        if k == first - 1:
            held = r[anchor]
        if first <= k < end:
            r[anchor] = held
        ms = (LAB_START_S * 1000 + int(f[8], 16) - tick0) % (86400 * 1000)
        hh, rest = divmod(ms, 3600_000)
        mm, rest = divmod(rest, 60_000)
        rows.append(f"{hh:02d}{mm:02d}{rest // 1000:02d}{rest % 1000:03d}\t0\t" + "\t".join(map(str, r)))
    return ("\r\n".join(rows) + "\r\n").encode()


def ros_text(capture: bytes) -> bytes:
    """A ROS driver's text log of the tag capture's ``mc`` reports: ``data: [u'mc', u'0f', ...]``."""
    return b"".join(("data: [" + ", ".join(f"u'{x}'" for x in f) + "]\n").encode() for f in _mc_lines(capture))


def main() -> None:
    rng = random.Random(20170412)
    tag = trek_tag(rng)
    (HERE / "trek1000_tag_t0.txt").write_bytes(tag)
    (HERE / "trek1000_lab.tsv").write_bytes(lab_table(tag))
    (HERE / "ros_driver.txt").write_bytes(ros_text(tag))
    (HERE / "trek1000_anchor_a0.txt").write_bytes(trek_anchor(rng))
    (HERE / "20170412_101500RTLS_log.txt").write_bytes(rtls_log(rng))
    (HERE / "dwm1001_lec.txt").write_bytes(dwm_lec(rng))
    site = {"anchors": {k: list(v) for k, v in ANCHORS.items()},
            "description": "the room of the sample captures: anchors at the corners (metres)"}
    (HERE / "site.json").write_text(json.dumps(site, indent=2) + "\n")
    dwm = {"anchors": {DWM_IDS[k]: list(v) for k, v in ANCHORS.items()},
           "description": "the sample room with the DWM1001 anchors named by their ids, as lec prints them"}
    (HERE / "site_dwm1001.json").write_text(json.dumps(dwm, indent=2) + "\n")
    rows = ["t,x,y"] + [f"{k / RATE_HZ:.1f},{walk(k / RATE_HZ)[0]:.4f},{walk(k / RATE_HZ)[1]:.4f}"
                        for k in range(RATE_HZ * SECONDS)]
    (HERE / "truth_t0.csv").write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
