"""Issue 14's "data lost per signal": a live ``uwb localize - --algo ils -o track.csv`` fed 100 epochs from a
pipe that stays open, then SIGINT, SIGTERM, SIGHUP or SIGKILL; rows kept at the output path (and in a leftover
``.uwb-*.part``), exit code. docs/reliability.md has the figures.

    python benchmarks/signals.py            # 5 trials per signal (about a minute)
    python benchmarks/signals.py --trials 20
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
UWB = str(Path(sys.executable).with_name("uwb"))
WALK, SITE = ROOT / "samples" / "sim" / "walk.csv", ROOT / "samples" / "sim" / "site.json"


def lines_in(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def trial(sig: signal.Signals, rows: int = 100) -> tuple[int, int, int]:
    """(rows at the path, rows in leftover temporary files, exit code) after ``sig`` once ``rows`` are done."""
    lines = WALK.read_text().splitlines(keepends=True)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "track.csv"
        env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
        proc = subprocess.Popen([UWB, "localize", "-", "--site", str(SITE), "--algo", "ils", "-o", str(out)],
                                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        assert proc.stdin is not None
        proc.stdin.write("".join(lines[:rows + 1]).encode())
        proc.stdin.flush()
        deadline = time.monotonic() + 60
        while not any(lines_in(p) >= rows + 1 for p in Path(tmp).glob(".uwb-*.part")):
            if time.monotonic() > deadline:
                raise SystemExit("no rows after 60 s")
            time.sleep(0.05)
        proc.send_signal(sig)
        proc.wait(timeout=30)
        proc.stdin.close()
        kept = max(lines_in(out) - 1, 0)
        left = sum(max(lines_in(p) - 1, 0) for p in Path(tmp).glob(".uwb-*.part"))
        return kept, left, proc.returncode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    print("signal   trials  rows kept at the path (of 100)  rows in a leftover .part  exit codes")
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGKILL):
        results = [trial(sig) for _ in range(args.trials)]
        kept = sorted({k for k, _, _ in results})
        left = sorted({x for _, x, _ in results})
        codes = sorted({c for _, _, c in results})
        print(f"{sig.name:8s} {args.trials:6d}  {kept!s:30s}  {left!s:24s}  {codes}", flush=True)


if __name__ == "__main__":
    main()
