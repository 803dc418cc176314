"""The filter kernels alone: in-process time per epoch of every filter, compiled and plain, history on and off,
against FilterPy's EKF and CKF in the same process, and numba's cost at a process's first compiled call (JIT,
and the ahead-of-time module: ``python -m uwbcli.algorithms.aot`` builds it).

    python benchmarks/kernels.py                  # compiled (numba installed), then a UWB_NO_JIT=1 child
    python benchmarks/kernels.py --only epochs    # just this process's per-epoch table
    python benchmarks/kernels.py --only load      # just the first-call cost (fresh processes)
    python benchmarks/kernels.py --only breakeven # the epoch count where compiling pays (whole runs, minutes)

``epochs``: one seeded simulated walk (4 anchors at the corners of a 10 x 8 m room, 10 Hz; what ``perf.py --only
methods`` runs). Per filter, ``Estimator.run`` (a fresh estimator each time) on the first ``--short`` epochs and
on all ``--long`` epochs; the per-epoch cost is the difference over the extra epochs (what a long log pays an
epoch: the estimator's set-up, its first fix and the per-run allocations cancel), and the short run's time / its
epochs (what ``perf.py`` reports) is printed beside it; CPU time of this process. history on: ``run`` as bench
and ``--smooth`` call it; off: ``keep_history = False``, as streaming ``uwb localize``. The minimum of
``--repeat`` runs (a shared machine: the minimum is the least disturbed run). FilterPy's bare predict + update
per epoch on the same model and start (perf.py's peers) is the reference.

``load``: a fresh process runs a 600-epoch ekf-c (ckf-c) log with ``UWB_JIT_MIN_EPOCHS=0`` (the kernels
compiled, from numba's cache), with the ahead-of-time module (``UWB_AOT_MIN_EPOCHS=0``: its name, hashing the
sources, and its load and binding are timed) and with the thresholds above the log (plain, numba not loaded),
and prints the CPU
time of each phase of the compiled run's fixed cost: llvmlite (and LLVM's library), ``import numba``,
``scipy.linalg`` (numba's BLAS check imports it at numba's set-up), the rest of numba's set-up at a process's
first compiled call (its typing and lowering registries, its runtime), making the dispatchers
(``jit.compile_kernels``), the first fix (its plausibility check loads that kernel) and the filter's loop (loads
``ekf_track``), then a second run (the epochs alone), with the kernels actually loaded, and the interpreter's
shutdown (the child's CPU time after its last line: what ``uwb`` skips once the exit functions have run);
medians of ``--runs`` processes after one that fills the cache.

Numbers are printed, never asserted.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from uwbcli.cli.main import one_blas_thread  # noqa: E402

one_blas_thread()  # as `uwb` does, before numpy loads

FILTERS = ["ekf", "ekf-ec", "ekf-c", "ckf", "ckf-c"]


def best(fn: Callable[[], object], repeat: int, warmup: bool = True) -> float:
    """The least CPU seconds of ``repeat`` calls of ``fn`` (a shared machine: the least disturbed), after one
    untimed call unless not ``warmup`` (benchmarks/mcap_split.py: its calls are whole runs)."""
    if warmup:
        fn()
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
    # the ahead-of-time module when it is built (UWB_NO_AOT=1: numba's JIT), else the JIT, else plain
    mode = jit.mode() if (jit.AOT and jit.load_kernels()) or jit.compile_kernels() else "plain"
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
import sys, time
clock = time.process_time  # CPU time of this process: on a shared machine, less of the other processes' load
from uwbcli.cli.main import one_blas_thread
one_blas_thread()
import numpy as np
from uwbcli.algorithms import REGISTRY, Tuning, jit
from uwbcli.simulate import Scenario, layout_anchors, simulate_walk
from uwbcli.localize import prepare_ranges
from uwbcli.model import RangeTable
sim = simulate_walk(Scenario(anchors=layout_anchors(4, "corners"), duration_s=60.0, seed=1))
prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site)
est = REGISTRY[sys.argv[1]](prep.anchors_xy, Tuning(), prep.anchor_ids)
marks = []
t0 = clock()
def mark():
    global t0
    now = clock()
    marks.append(now - t0)
    t0 = now
if sys.argv[2] == "aot":
    from uwbcli.algorithms import exports
    exports.kernels_name()  # hashing the sources (the module's name)
    mark()
    assert jit.load_kernels(), "no AOT module: python -m uwbcli.algorithms.aot"
    mark()
if sys.argv[2] == "compiled":
    import llvmlite.binding  # noqa: F401  # and LLVM's shared library with it
    mark()
    import numba  # noqa: F401
    mark()
    import scipy.linalg  # noqa: F401  # what numba's BLAS check (numba.np.arraymath) imports at its set-up
    mark()
    from numba.core.registry import cpu_target
    cpu_target.target_context.refresh()  # numba's set-up at a process's first compiled call: its typing and
    mark()                               # lowering registries (numba.np.arraymath, ...), its runtime
    jit.compile_kernels()
    mark()
est.run(prep.t[:1], prep.ranges[:1])  # the first fix alone (its plausibility check: a kernel called from Python)
mark()
est.run(prep.t[1:], prep.ranges[1:])  # the filter's loop (the kernel Python calls) on the other 599 epochs
mark()
est = REGISTRY[sys.argv[1]](prep.anchors_xy, Tuning(), prep.anchor_ids)
est.run(prep.t, prep.ranges)  # a second run: the epochs alone
mark()
loaded = [f.__name__ for f, d in jit._COMPILED.items() if getattr(d, "signatures", True)]
print(" ".join(f"{m:.6f}" for m in marks), f"{clock():.6f}", ",".join(loaded) or "-", len(jit._COMPILED),
      "numba" in sys.modules)
"""
LOAD_PHASES = ["llvmlite + LLVM", "import numba", "scipy.linalg", "numba set-up", "dispatchers",
               "first fix", "track", "second run"]


def load_table(runs: int) -> None:
    """Each phase of a compiled run's fixed cost, CPU ms, median of ``runs`` fresh processes (after one that
    fills numba's cache), numba's JIT and the ahead-of-time module, against the same run plain (the thresholds
    above the log: numba not loaded)."""
    print(f"load: a fresh process, 600 epochs; CPU ms per phase, median of {runs} processes after one that fills "
          "numba's cache")
    high = "1000000000"
    modes = (("compiled", {"UWB_JIT_MIN_EPOCHS": "0", "UWB_NO_AOT": "1"}),
             ("aot", {"UWB_JIT_MIN_EPOCHS": high, "UWB_AOT_MIN_EPOCHS": "0"}),
             ("plain", {"UWB_JIT_MIN_EPOCHS": high, "UWB_AOT_MIN_EPOCHS": high}))
    for name in ("ekf-c", "ckf-c"):
        med: dict[str, list[float]] = {}
        loaded = numba_in_aot = ""
        for mode, env in modes:
            rows = []
            for _ in range(runs + 1):
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                out = subprocess.run([sys.executable, "-c", LOAD_CHILD, name, mode], env={**os.environ, **env},
                                     cwd=ROOT, check=True, capture_output=True, text=True).stdout.split()
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                total = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
                rows.append([float(v) * 1e3 for v in out[:-4]] + [(total - float(out[-4])) * 1e3])
                if mode == "compiled":
                    loaded = f"{out[-3].replace(',', ', ')} ({out[-2]} dispatchers made)"
                if mode == "aot":
                    numba_in_aot = out[-1]
            med[mode] = [statistics.median(r[i] for r in rows[1:]) for i in range(len(rows[0]))]
        c, p, a = med["compiled"], med["plain"], med["aot"]
        phases = dict(zip(LOAD_PHASES, c))
        print(f"  {name} compiled: " + ", ".join(f"{k} {v:.1f}" for k, v in phases.items()))
        print(f"  {name} plain:    first fix {p[0]:.1f}, track {p[1]:.1f}, second run {p[2]:.1f}, shutdown {p[3]:.1f}")
        print(f"  {name}: the interpreter's shutdown with numba loaded {c[8]:.0f} ms against {p[3]:.0f} plain "
              "(`uwb` runs the exit functions and skips the rest of it: cli/main.py _nothing_at_exit)")
        numba_own = sum(c[:4])
        loads = c[5] + c[6] - c[7]  # the first run's two calls less the same epochs compiled: loads, first typing
        fixed = sum(c[:7]) - (p[0] + p[1])
        print(f"  {name}: fixed cost of the compiled path {fixed:.0f} ms (its first run {sum(c[:7]):.0f} against "
              f"{p[0] + p[1]:.0f} plain): numba, LLVM and scipy.linalg {numba_own:.0f} ms, dispatchers "
              f"{c[4]:.1f} ms, kernel loads and first typing {loads:.0f} ms; kernels loaded: {loaded}")
        print(f"  {name} aot:      module name {a[0]:.1f}, load and bind {a[1]:.1f}, first fix {a[2]:.1f}, track "
              f"{a[3]:.1f}, second run {a[4]:.1f}, shutdown {a[5]:.1f} (numba imported: {numba_in_aot})")
        print(f"  {name}: fixed cost of the AOT path {a[0] + a[1] + a[2] - p[0]:.1f} ms (module name, load and bind, "
              f"first fix against plain); its whole first run {sum(a[:4]):.1f} ms against {p[0] + p[1]:.1f} plain")


def breakeven_table(runs: int, workdir: Path) -> None:
    """The epoch count at which a whole `uwb localize` (CSV in and out) costs the same compiled as plain (the
    thresholds above the log: numba not loaded), per filter, for numba's JIT (``UWB_JIT_MIN_EPOCHS=0``,
    ``UWB_NO_AOT=1``) and for the ahead-of-time module (``UWB_AOT_MIN_EPOCHS=0``; built first): each path's CPU
    time on simulated walks of 60, 600 and 6000 epochs (median of ``runs``, interleaved, after a warm-up), a
    line fitted to each, break-even = (fixed cost difference) / (per-epoch difference)."""
    import numpy as np

    from uwbcli.algorithms import jit

    uwb = [str(Path(sys.executable).with_name("uwb"))]
    lengths = (60, 600, 6000)
    assert jit.build_kernels(), "the AOT module cannot be built here"
    for n in lengths:
        d = workdir / f"walk{n}"
        if not (d / "walk.csv").exists():
            subprocess.run(uwb + ["simulate", "-d", str(d), "--anchors", "4", "--layout", "corners", "--duration",
                                  str(n / 10), "--log-format", "csv"], check=True, capture_output=True)
    high = "1000000000"
    envs = {"plain": {**os.environ, "UWB_JIT_MIN_EPOCHS": high, "UWB_AOT_MIN_EPOCHS": high},
            "jit": {**os.environ, "UWB_JIT_MIN_EPOCHS": "0", "UWB_NO_AOT": "1"},
            "aot": {**os.environ, "UWB_JIT_MIN_EPOCHS": high, "UWB_AOT_MIN_EPOCHS": "0"}}

    def cpu(cmd: list[str], env: dict[str, str]) -> float:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run(cmd, env=env, check=True, capture_output=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime

    print(f"breakeven: whole `uwb localize` CSV -> CSV, CPU s, median of {runs} interleaved runs; line fits over "
          f"{', '.join(map(str, lengths))} epochs")
    for algo in FILTERS:
        med: dict[str, list[float]] = {mode: [] for mode in envs}
        for n in lengths:
            d = workdir / f"walk{n}"
            cmd = uwb + ["localize", str(d / "walk.csv"), "--site", str(d / "site.json"), "--algo", algo, "-o",
                         str(d / "track.csv")]
            times: dict[str, list[float]] = {mode: [] for mode in envs}
            for env in envs.values():
                cpu(cmd, env)  # warm-up (numba's cache)
            for _ in range(runs):
                for mode, env in envs.items():
                    times[mode].append(cpu(cmd, env))
            for mode in envs:
                med[mode].append(statistics.median(times[mode]))
        p, a = np.polyfit(lengths, med["plain"], 1)
        for mode in ("jit", "aot"):
            c, b = np.polyfit(lengths, med[mode], 1)
            even = (b - a) / (p - c) if p > c else float("inf")
            # the fits weigh the longest log most; from the two shortest alone (a break-even of tens of epochs)
            (p0, p1), (c0, c1) = med["plain"][:2], med[mode][:2]
            slope = ((p1 - p0) - (c1 - c0)) / (lengths[1] - lengths[0])
            short = (c0 - p0) / slope + lengths[0] if slope > 0 else float("inf")
            print(f"  {algo:7s} plain {a:.3f} s + {p * 1e6:5.1f} us/epoch, {mode} {b:.3f} s + {c * 1e6:5.1f} us/epoch "
                  f"({', '.join(f'{x:.3f}/{y:.3f}' for x, y in zip(med['plain'], med[mode]))} s): fixed cost "
                  f"{b - a:.3f} s, break-even {max(even, 0.0):,.0f} epochs ({max(short, 0.0):,.0f} from the "
                  f"{lengths[0]} and {lengths[1]}-epoch logs alone)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default="epochs,plain,load",
                    help="sections: epochs, plain (a UWB_NO_JIT child), load; also breakeven (minutes)")
    ap.add_argument("--short", type=int, default=600)
    ap.add_argument("--long", type=int, default=6000)
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--runs", type=int, default=7, help="fresh processes per load row")
    ap.add_argument("--no-peers", action="store_true", help="skip FilterPy")
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/uwb-kernels"), help="breakeven's simulated walks")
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
    if "breakeven" in sections:
        breakeven_table(max(3, args.runs // 2), args.workdir)


if __name__ == "__main__":
    main()
