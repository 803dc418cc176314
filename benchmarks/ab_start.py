"""A/B of a short run's start-up: this tree against another commit, on the same machine, interleaved.

    python benchmarks/ab_start.py --before cb6d3e3              # 25 rounds of a 10-epoch localize, ekf-c and ils
    python benchmarks/ab_start.py --before HEAD~3 --rounds 40

Each side runs `uwb localize WALK --site SITE -o TRACK --algo A` as ``python -c "... main()"`` with its tree first
on PYTHONPATH (the other commit from a temporary ``git worktree``, removed at the end), from a directory outside
both trees, with one BLAS thread and bytecode written by a warm-up round. Printed: each side's median and least
wall time, and the median over the rounds of (before - now), which cancels most of the machine's drift.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
ALGOS = ("ekf-c", "ils")
RUN = ("import sys; sys.argv = ['uwb', 'localize', sys.argv[1], '--site', sys.argv[2], '-o', sys.argv[3], "
       "'--algo', sys.argv[4]]\nfrom uwbcli.cli.main import main\nmain()")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, help="the commit to compare this tree with")
    parser.add_argument("--rounds", type=int, default=25)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="uwb-ab-") as tmp:
        work = Path(tmp)
        old = work / "before"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "-q", "--detach", str(old), args.before],
                       check=True)
        try:
            return _compare(work, {f"before ({args.before})": old, "now": REPO}, args.rounds)
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(old)], check=False)


def _compare(work: Path, trees: dict[str, Path], rounds: int) -> int:
    env0 = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    env0.pop("PYTHONDONTWRITEBYTECODE", None)
    walk = work / "walk"
    subprocess.run([sys.executable, "-c", "from uwbcli.cli.main import main; main()", "simulate", "-d", str(walk),
                    "--anchors", "4", "--layout", "corners", "--duration", "1", "--log-format", "csv"],
                   check=True, capture_output=True, cwd=work, env=dict(env0, PYTHONPATH=str(REPO)))
    times: dict[tuple[str, str], list[float]] = {(t, a): [] for t in trees for a in ALGOS}

    def once(tree: str, algo: str) -> float:
        cmd = [sys.executable, "-c", RUN, str(walk / "walk.csv"), str(walk / "site.json"), str(work / "track.csv"),
               algo]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=work, env=dict(env0, PYTHONPATH=str(trees[tree])),
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - t0

    for tree in trees:  # warm-up: bytecode, page cache
        for algo in ALGOS:
            once(tree, algo)
    for _ in range(rounds):
        for tree in trees:
            for algo in ALGOS:
                times[(tree, algo)].append(once(tree, algo))
    for (tree, algo), v in times.items():
        print(f"{tree:24s} {algo:6s} median {1e3 * statistics.median(v):6.1f} ms  least {1e3 * min(v):6.1f} ms")
    before, now = list(trees)
    for algo in ALGOS:
        gain = [b - a for a, b in zip(times[(now, algo)], times[(before, algo)], strict=True)]
        print(f"{algo}: before - now, median over {rounds} rounds: {1e3 * statistics.median(gain):.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
