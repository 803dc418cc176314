"""The cost of many tags in one log: `uwb localize` on the same 5,000 epochs split over 1, 50 or 5,000 tags.

    python benchmarks/many_tags.py                    # ils ils-c dsrm ds, 1 / 50 / 5,000 tags, 3 runs each
    python benchmarks/many_tags.py --methods ils --tags 5000 --runs 1

The log: `uwb simulate --anchors 5 --layout corners --nlos-rate 0.05 --duration 500` (5,000 epochs at 10 Hz),
its rows retagged T0, T1, ... in turn (every 20th epoch with one range blanked, so that the epochs do not all
share one anchor set), written as CSV in a temporary folder. Each run is the installed ``uwb`` as a subprocess;
the figure is its CPU time (user + system, the children's rusage: the machine is shared), the median of the
runs, the methods and tag counts interleaved. A method whose estimator keeps nothing from one epoch to the next
(localize/methods.MEMORYLESS: ils, ils-c, dsrm) runs every tag's epochs in one call, so its cost should not
grow with the tags; ds (continuity between a tag's fixes) still runs once per tag.

Numbers are printed, never asserted.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

UWB = str(Path(sys.executable).with_name("uwb")) if Path(sys.executable).with_name("uwb").exists() else "uwb"
EPOCHS = 5000


def make_log(folder: Path, tags: int) -> Path:
    scenario = folder / "scenario"
    if not scenario.exists():
        subprocess.run([UWB, "simulate", "-d", str(scenario), "--anchors", "5", "--layout", "corners",
                        "--nlos-rate", "0.05", "--duration", str(EPOCHS / 10), "--seed", "3", "--log-format", "csv"],
                       check=True, capture_output=True)
    lines = (scenario / "walk.csv").read_text().splitlines()
    head, rows = lines[0].split(","), lines[1:EPOCHS + 1]
    at = head.index("tag")
    out = folder / f"tags{tags}.csv"
    with out.open("w") as f:
        f.write(",".join(head) + "\n")
        for i, row in enumerate(rows):
            cells = row.split(",")
            cells[at] = f"T{i % tags}"
            if i % 20 == 7:
                cells[at + 1 + i % (len(head) - at - 1)] = ""
            f.write(",".join(cells) + "\n")
    return out


def cpu_seconds(args: list[str]) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run([UWB, *args], capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"uwb {' '.join(args)} failed:\n{done.stderr.decode()}")
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", default=["ils", "ils-c", "dsrm", "ds"])
    parser.add_argument("--tags", nargs="+", type=int, default=[1, 50, 5000])
    parser.add_argument("--runs", type=int, default=3)
    opts = parser.parse_args()
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)  # timed as a user runs it: with bytecode
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        logs = {n: make_log(folder, n) for n in opts.tags}
        site = folder / "scenario" / "site.json"
        times: dict[tuple[str, int], list[float]] = {}
        for _ in range(opts.runs):
            for method in opts.methods:
                for n in opts.tags:
                    times.setdefault((method, n), []).append(cpu_seconds(
                        ["localize", str(logs[n]), "--site", str(site), "--algo", method, "-o",
                         str(folder / "track.csv")]))
        print(f"uwb localize, {EPOCHS} epochs, CPU s (median of {opts.runs}):")
        print("method  " + "".join(f"{f'{n} tag(s)':>14}" for n in opts.tags))
        for method in opts.methods:
            print(f"{method:<8}" + "".join(f"{statistics.median(times[method, n]):>14.2f}" for n in opts.tags))


if __name__ == "__main__":
    main()
