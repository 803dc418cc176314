"""Speed-up of ``--jobs N`` against a sequential run on many one-minute logs (docs/performance.md, "Many logs").

    python benchmarks/jobs.py                  # 32 logs, --jobs 2 (a few minutes on 2 cores)
    python benchmarks/jobs.py --logs 8 --jobs 2 --only localize

The logs: ``uwb simulate -o DIR/walk_SS.csv --seed SS`` (the paper scenario, 60 s at 10 Hz, 600 epochs each,
seeds 0..N-1) in a temporary folder, with the scenario's site.json and path.csv. Each task runs the installed
``uwb`` as a subprocess (wall time, what a user waits for), once sequentially and once with ``--jobs N``, and
checks the outputs: the track files byte-identical, the bench reports identical but for ``time_per_epoch_us``.

- ``localize``: ``uwb localize DIR/*.csv --algo ckf-c -o OUT/`` (32 x 600 epochs: each log takes milliseconds,
  so the workers' start-up is most of a parallel run);
- ``selfcal``: the same with ``--algo selfcal`` (a batch solve per log, a second or so each);
- ``bench``: ``uwb bench DIR/*.csv --path path.csv --algo all --repeat 1`` (every method, each log scored).

Numbers are printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from uwbcli.bench.report import without_timings  # noqa: E402

UWB = str(Path(sys.executable).with_name("uwb")) if Path(sys.executable).with_name("uwb").exists() else "uwb"

TASKS = ("localize", "selfcal", "bench")


def make_logs(folder: Path, count: int) -> None:
    (folder / "logs").mkdir()
    subprocess.run([UWB, "simulate", "-d", str(folder / "scenario"), "--log-format", "csv"], check=True,
                   capture_output=True)
    for seed in range(count):
        subprocess.run([UWB, "simulate", "--seed", str(seed), "--log-format", "csv", "-o",
                        str(folder / "logs" / f"walk_{seed:02d}.csv")], check=True, capture_output=True)


def run(args: list[str]) -> float:
    start = time.perf_counter()
    done = subprocess.run([UWB, *args], capture_output=True)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"uwb {' '.join(args)} failed:\n{done.stderr.decode()}")
    return seconds


def same_tracks(a: Path, b: Path) -> bool:
    names = sorted(os.listdir(a))
    return names == sorted(os.listdir(b)) and all((a / n).read_bytes() == (b / n).read_bytes() for n in names)


def task(name: str, folder: Path, jobs: int) -> tuple[float, float, bool]:
    logs = str(folder / "logs" / "*.csv")
    site = str(folder / "scenario" / "site.json")
    if name == "bench":
        base = ["bench", logs, "--site", site, "--path", str(folder / "scenario" / "path.csv"), "--algo", "all",
                "--repeat", "1"]
        seq = run([*base, "--json", str(folder / "seq.json")])
        par = run([*base, "--json", str(folder / "par.json"), "--jobs", str(jobs)])
        docs = [without_timings(json.loads((folder / f).read_text())) for f in ("seq.json", "par.json")]
        return seq, par, docs[0] == docs[1]
    algo = "ckf-c" if name == "localize" else "selfcal"
    for out in ("seq", "par"):
        shutil.rmtree(folder / out, ignore_errors=True)
    seq = run(["localize", logs, "--site", site, "--algo", algo, "-o", f"{folder / 'seq'}/"])
    par = run(["localize", logs, "--site", site, "--algo", algo, "-o", f"{folder / 'par'}/", "--jobs", str(jobs)])
    return seq, par, same_tracks(folder / "seq", folder / "par")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--logs", type=int, default=32)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--only", default=",".join(TASKS), help="comma-separated: " + ", ".join(TASKS))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="uwb-jobs-") as tmp:
        folder = Path(tmp)
        start = time.perf_counter()
        make_logs(folder, args.logs)
        print(f"{args.logs} one-minute logs made in {time.perf_counter() - start:.1f} s ({os.cpu_count()} CPUs)",
              file=sys.stderr)
        print(f"| task ({args.logs} logs x 600 epochs) | sequential | --jobs {args.jobs} | speed-up | identical |")
        print("|---|---:|---:|---:|---|")
        for name in args.only.split(","):
            seq, par, same = task(name.strip(), folder, args.jobs)
            print(f"| {name} | {seq:.1f} s | {par:.1f} s | {seq / par:.2f}x | {'yes' if same else 'NO'} |",
                  flush=True)


if __name__ == "__main__":
    main()
