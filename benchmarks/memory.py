"""Issue 14 item 10 and issue 18's smoother target: memory per epoch of whole-log work, and the RTS time per epoch.

    python benchmarks/memory.py                      # 1 h log (36,000 epochs): a few minutes on 2 cores
    python benchmarks/memory.py --hours 1 10         # and a 10 h log (360,000 epochs: much longer)
    python benchmarks/memory.py --skip-bench         # localize --smooth and the smoother time only

Memory: each command runs as its own ``uwb`` process and its peak RSS is read with ``os.wait4``; the baseline
is the same command on a 60 s log (600 epochs: imports, numba's kernels, a few buffers), and

    memory per epoch = (peak RSS(long log) - peak RSS(60 s log)) / (epochs(long) - epochs(60 s))

for ``uwb localize LOG --algo ekf-c --smooth`` and ``uwb bench LOG --algo <every method but selfcal> --repeat
1`` (with and without ``--smooth``). Targets (issue 14): <= 1 KB an epoch. The logs are simulated once
(``uwb simulate --duration``) into a temporary folder.

Smoother time: a fresh ekf-c runs the 1 h log (``run``), then the RTS pass over its history
(``smooth_track``), best of 5, per epoch; target (issue 18) <= 15 us an epoch.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
UWB = str(Path(sys.executable).with_name("uwb"))
BENCH_METHODS = "ils,ds,dsrm,ils-c,ekf,ekf-ec,ekf-c,ckf,ckf-c"  # selfcal is a batch LSQ: minutes on hours
TARGET_BYTES = 1024
TARGET_SMOOTH_US = 15.0


def peak_rss_kb(cmd: list[str]) -> int:
    """Peak resident set size (KB) of one child process running ``cmd`` (its output discarded by the command)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {err.strip()}")
    return int(usage.ru_maxrss)


def simulate(folder: Path, seconds: float) -> Path:
    if not (folder / "walk.mcap").exists():
        subprocess.run([UWB, "simulate", "-d", str(folder), "--duration", str(seconds), "--log-format", "mcap",
                        "--seed", "1"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return folder


def commands(d: Path, out: Path) -> dict[str, list[str]]:
    log, site, truth = str(d / "walk.mcap"), str(d / "site.json"), str(d / "truth.csv")
    bench = [UWB, "bench", log, "--site", site, "--truth", truth, "--algo", BENCH_METHODS, "--repeat", "1",
             "--json", str(out / "bench.json")]
    return {"localize --smooth (ekf-c)": [UWB, "localize", log, "--site", site, "--algo", "ekf-c", "--smooth",
                                          "-o", str(out / "track.csv")],
            "bench (9 methods)": bench,
            "bench --smooth (9 methods + 5 rts)": bench + ["--smooth"]}


def smoother_us(d: Path, repeats: int = 5) -> tuple[float, float]:
    """(filter run, RTS pass) in microseconds per epoch, best of ``repeats``, ekf-c on the log in ``d``."""
    import numpy as np

    from uwbcli.algorithms import make_estimator
    from uwbcli.algorithms.smoother import smooth_track
    from uwbcli.io.rangelog import load_range_table
    from uwbcli.io.site import read_site
    from uwbcli.localize import prepare_ranges

    prep = prepare_ranges(load_range_table(str(d / "walk.mcap")), read_site(str(d / "site.json")))
    ranges = prep.ranges_for(True)
    best_run = best_rts = float("inf")
    for _ in range(repeats):
        est = make_estimator("ekf-c", prep.anchors_xy, anchor_ids=prep.anchor_ids)
        t0 = time.perf_counter()
        est.run(prep.t, ranges)
        t1 = time.perf_counter()
        out = smooth_track(est)
        t2 = time.perf_counter()
        assert np.isfinite(out["x"]).any()
        best_run, best_rts = min(best_run, t1 - t0), min(best_rts, t2 - t1)
    n = len(prep.t)
    return 1e6 * best_run / n, 1e6 * best_rts / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, nargs="+", default=[1.0])
    ap.add_argument("--skip-bench", action="store_true")
    ap.add_argument("--dir", help="keep the simulated logs here (default: a temporary folder)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.dir or tmp)
        out = Path(tmp)
        short = simulate(base / "60s", 60)
        rows = []
        for hours in args.hours:
            long = simulate(base / f"{hours:g}h", hours * 3600)
            n_long, n_short = int(hours * 36000), 600
            for name, cmd in commands(long, out).items():
                if args.skip_bench and name.startswith("bench"):
                    continue
                base_kb = peak_rss_kb(commands(short, out)[name])
                peak_kb = peak_rss_kb(cmd)
                per_epoch = (peak_kb - base_kb) * 1024 / (n_long - n_short)
                rows.append((f"{hours:g} h", name, base_kb / 1024, peak_kb / 1024, per_epoch))
                print(f"{hours:g} h  {name:36s} baseline {base_kb / 1024:6.0f} MB  peak {peak_kb / 1024:6.0f} MB  "
                      f"{per_epoch:6.0f} B/epoch  ({'ok' if per_epoch <= TARGET_BYTES else 'over'} 1 KB)",
                      flush=True)
        run_us, rts_us = smoother_us(simulate(base / f"{args.hours[0]:g}h", args.hours[0] * 3600))
        print(f"ekf-c run {run_us:.1f} us/epoch, RTS pass {rts_us:.1f} us/epoch "
              f"({'ok' if rts_us <= TARGET_SMOOTH_US else 'over'} {TARGET_SMOOTH_US:g} us)")


if __name__ == "__main__":
    main()
