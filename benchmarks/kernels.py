"""The filter kernels alone: in-process time per epoch of every filter, compiled and plain, history on and off,
against FilterPy's EKF and CKF in the same process, and numba's cost at a process's first compiled call.

    python benchmarks/kernels.py                  # compiled (numba installed), then a UWB_NO_JIT=1 child
    python benchmarks/kernels.py --only epochs    # just this process's per-epoch table
    python benchmarks/kernels.py --only load      # just the first-call cost (fresh processes)

``epochs``: one seeded simulated walk (4 anchors at the corners of a 10 x 8 m room, 10 Hz; what ``perf.py --only
methods`` runs). Per filter, ``Estimator.run`` (a fresh estimator each time) on the first ``--short`` epochs and
on all ``--long`` epochs; the per-epoch cost is the difference over the extra epochs (what a long log pays an
epoch: the estimator's set-up, its first fix and the per-run allocations cancel), and the short run's time / its
epochs (what ``perf.py`` reports) is printed beside it; CPU time of this process. history on: ``run`` as bench
and ``--smooth`` call it; off: ``keep_history = False``, as streaming ``uwb localize``. The minimum of
``--repeat`` runs (a shared machine: the minimum is the least disturbed run). FilterPy's bare predict + update
per epoch on the same model and start (perf.py's peers) is the reference.

``load``: a fresh process runs a short ekf-c log with ``UWB_JIT_MIN_EPOCHS=0`` (the kernels compiled, from
numba's cache) and with ``UWB_NO_JIT=1`` and prints the import of numba, the compile call and the run; the
first of the runs fills the cache and is not counted.

Numbers are printed, never asserted.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from uwbcli.cli.main import one_blas_thread  # noqa: E402

one_blas_thread()  # as `uwb` does, before numpy loads

FILTERS = ["ekf", "ekf-ec", "ekf-c", "ckf", "ckf-c"]


def best(fn, repeat: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t0 = time.process_time()  # CPU time: on a shared machine, less of the other processes' load
        fn()
        times.append(time.process_time() - t0)
    return min(times)


def epochs_table(short: int, long: int, repeat: int, peers: bool) -> None:
    import numpy as np

    from uwbcli.algorithms import REGISTRY, Tuning, jit
    from uwbcli.localize import prepare_ranges
    from uwbcli.model import RangeTable
    from uwbcli.simulate import Scenario, layout_anchors, simulate_walk

    sim = simulate_walk(Scenario(anchors=layout_anchors(4, "corners"), duration_s=long / 10.0, seed=1))
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site)
    t, ranges, anchors = prep.t, prep.ranges, prep.anchors_xy
    long = len(t)
    mode = "compiled" if jit.compile_kernels() else "plain"
    print(f"epochs ({mode}): {short} and {long} epochs, 4 anchors; us per epoch (min of {repeat} runs)")
    print(f"{'filter':8s} {'history':>8s} {'per extra epoch':>16s} {'short run / epoch':>18s}")
    tuning = Tuning()
    for name in FILTERS:
        cls = REGISTRY[name]
        for history in (True, False):
            def run(n: int, cls=cls, history=history) -> None:
                est = cls(anchors, tuning, prep.anchor_ids)
                est.keep_history = history
                est.run(t[:n], ranges[:n])

            s = best(lambda: run(short), repeat)
            ln = best(lambda: run(long), max(1, repeat // 3))
            print(f"{name:8s} {'on' if history else 'off':>8s} {(ln - s) / (long - short) * 1e6:16.2f} "
                  f"{s / short * 1e6:18.2f}")
    if not peers:
        return
    import perf

    for name, peer_fn in (("ekf-c", perf.filterpy_ekf), ("ckf-c", perf.filterpy_ckf)):
        est = REGISTRY[name](anchors, tuning, prep.anchor_ids)
        est.run(t[:short], ranges[:short])
        k0 = int(np.searchsorted(t, est.history[0].t))
        s = best(lambda peer_fn=peer_fn, est=est: peer_fn(est, t[:short], ranges[:short]), max(1, repeat // 3))
        print(f"FilterPy {'EKF' if name.startswith('ekf') else 'CKF'} ({name}'s model): "
              f"{s / max(1, short - k0 - 1) * 1e6:.1f} us per epoch")


LOAD_CHILD = """
import time, sys
t0 = time.perf_counter()
import numpy as np
from uwbcli.algorithms import REGISTRY, Tuning, jit
from uwbcli.simulate import Scenario, layout_anchors, simulate_walk
from uwbcli.localize import prepare_ranges
from uwbcli.model import RangeTable
sim = simulate_walk(Scenario(anchors=layout_anchors(4, "corners"), duration_s=60.0, seed=1))
prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site)
t1 = time.perf_counter()
if jit.ENABLED:
    import numba  # noqa: F401
t2 = time.perf_counter()
est = REGISTRY[sys.argv[1]](prep.anchors_xy, Tuning(), prep.anchor_ids)
est.run(prep.t, prep.ranges)  # note_epochs compiles first (UWB_JIT_MIN_EPOCHS=0)
t3 = time.perf_counter()
est = REGISTRY[sys.argv[1]](prep.anchors_xy, Tuning(), prep.anchor_ids)
est.run(prep.t, prep.ranges)
t4 = time.perf_counter()
print(f"{t2 - t1:.3f} {t3 - t2:.3f} {t4 - t3:.3f}")
"""


def load_table(runs: int) -> None:
    print(f"load: a fresh process, 600 epochs; seconds (min of {runs} processes after one that fills the cache)")
    print(f"{'filter':8s} {'mode':>9s} {'import numba':>13s} {'first run':>10s} {'second run':>11s}")
    for name in ("ekf-c", "ckf-c"):
        for mode, env in (("compiled", {"UWB_JIT_MIN_EPOCHS": "0"}), ("plain", {"UWB_NO_JIT": "1"})):
            full = {**os.environ, **env}
            rows = []
            for _ in range(runs + 1):
                out = subprocess.run([sys.executable, "-c", LOAD_CHILD, name], env=full, cwd=ROOT, check=True,
                                     capture_output=True, text=True).stdout.split()
                rows.append([float(v) for v in out])
            a, b, c = (min(r[i] for r in rows[1:]) for i in range(3))
            print(f"{name:8s} {mode:>9s} {a:13.3f} {b:10.3f} {c:11.4f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default="epochs,plain,load", help="sections: epochs, plain (a UWB_NO_JIT child), load")
    ap.add_argument("--short", type=int, default=600)
    ap.add_argument("--long", type=int, default=6000)
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--runs", type=int, default=3, help="fresh processes per load row")
    ap.add_argument("--no-peers", action="store_true", help="skip FilterPy")
    args = ap.parse_args()
    sections = args.only.split(",")
    if "epochs" in sections:
        epochs_table(args.short, args.long, args.repeat, not args.no_peers)
    if "plain" in sections:
        sys.stdout.flush()
        subprocess.run([sys.executable, __file__, "--only", "epochs", "--short", str(args.short), "--long",
                        str(args.long), "--repeat", str(max(1, args.repeat // 3)), "--no-peers"],
                       env={**os.environ, "UWB_NO_JIT": "1"}, check=True)
    if "load" in sections:
        load_table(args.runs)


if __name__ == "__main__":
    main()
