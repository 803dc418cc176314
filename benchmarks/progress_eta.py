"""How honest the ETA of the long solves' bars is (docs/selfcal.md "Progress", docs/survey.md).

    python benchmarks/progress_eta.py                      # 10 min and 1 h walks: selfcal and survey
    python benchmarks/progress_eta.py --durations 600 --only selfcal

Each walk is simulated (``uwb simulate -d DIR --duration D --log-format mcap``; for the survey 6 anchors in the
corners with anchor-anchor reports, surveyed twice: walk + reports, and the walk alone with A0, A1, A2 fixed),
then solved in this process with the progress callback feeding a rich task, as the CLI's bar does. At every
update from 10 % on, the ETA rich shows (its speed over the last 30 s) plus the elapsed time is a prediction of
the run's length; printed: its range over the real length, and the prediction at 25, 50 and 75 %.
Numbers are printed, never asserted.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from rich.progress import Progress


def timed(solve: Callable[[Callable[[int, int, str], None]], object]) -> tuple[float, list[tuple[float, float, float]]]:
    """The run's wall time and, per update, (elapsed s, fraction done, rich's ETA s)."""
    bar = Progress(disable=True)
    task = bar.add_task("solve", total=None)
    seen: list[tuple[float, float, float]] = []
    start = time.monotonic()

    def update(done: int, total: int, stage: str) -> None:
        bar.update(task, completed=done, total=total)
        remaining = bar.tasks[0].time_remaining
        if remaining is not None:
            seen.append((time.monotonic() - start, done / total, remaining))

    solve(update)
    return time.monotonic() - start, seen


def report(label: str, length: float, seen: list[tuple[float, float, float]]) -> None:
    ratios = [(t + r) / length for t, f, r in seen if 0.1 <= f < 1.0]
    at = {q: next(((t + r) for t, f, r in seen if f >= q), float("nan")) for q in (0.25, 0.5, 0.75)}
    print(f"{label}: {length:.1f} s; predicted / real length from 10 % on {min(ratios):.2f}-{max(ratios):.2f}; "
          f"predicted at 25 / 50 / 75 %: {at[0.25]:.1f} / {at[0.5]:.1f} / {at[0.75]:.1f} s", flush=True)


UWB = str(Path(sys.executable).with_name("uwb")) if Path(sys.executable).with_name("uwb").exists() else "uwb"


def simulate(folder: Path, duration: int, *extra: str) -> None:
    subprocess.run([UWB, "simulate", "-d", str(folder), "--duration", str(duration), "--log-format", "mcap",
                    *extra], check=True, capture_output=True)


def selfcal(folder: Path, duration: int) -> None:
    from uwbcli.calibrate import calibration_from_walk
    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.site import read_site
    from uwbcli.model import RangeTable

    simulate(folder, duration)
    site = read_site(str(folder / "site.json"))
    table = RangeTable.from_epochs(read_range_log(str(folder / "walk.mcap")))
    report(f"calibrate --from-walk, {duration} s walk",
           *timed(lambda progress: calibration_from_walk(table, site, None, "huber", progress=progress)))


def survey(folder: Path, duration: int) -> None:
    from uwbcli.survey import SurveyOptions, parse_assignment, read_inputs
    from uwbcli.survey import survey as run

    simulate(folder, duration, "--anchors", "6", "--layout", "corners", "--noise", "0.1", "--anchor-ranges", "0.1")
    walk, pairs = str(folder / "walk.mcap"), str(folder / "anchor_ranges.mcap")
    for logs, fixes in (([walk, pairs], []), ([walk], ["A0=0,0", "A1=10,0", "A2=10,8"])):
        fixed = dict(parse_assignment(f, "--fix", (2, 3)) for f in fixes)
        inputs = read_inputs(logs, fixed, ())
        what = "walk + anchor-anchor" if len(logs) == 2 else "walk, 3 fixed"
        report(f"survey ({what}), {duration} s walk",
               *timed(lambda progress, i=inputs, f=fixed: run(i, SurveyOptions(fixed=f), progress=progress)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=int, nargs="+", default=[600, 3600])
    ap.add_argument("--only", choices=["selfcal", "survey"])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for d in args.durations:
            for name, fn in (("selfcal", selfcal), ("survey", survey)):
                if args.only in (None, name):
                    fn(Path(tmp) / f"{name}{d}", d)


if __name__ == "__main__":
    sys.exit(main())
