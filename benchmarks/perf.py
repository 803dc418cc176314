"""Performance of the localization methods against peers, and of `uwb localize` against the I/O floor.

    python benchmarks/perf.py                 # the default sections (about 2-3 minutes on 2 quiet cores)
    python benchmarks/perf.py --only methods  # just the per-method table
    python benchmarks/perf.py --only e2e,help,memory

1. ``methods``: one seeded simulated walk (4 anchors at the corners of a 10 x 8 m room, 10 Hz, no dropouts),
   prepared once (`prepare_ranges`, what `uwb localize`/`uwb bench` run on). Per method, the time of
   ``Estimator.run`` over the whole log divided by its epochs, against a peer run in this process on the same
   model and data, timed the same way (whole log, divided by epochs):

   - ekf, ekf-ec, ekf-c: FilterPy's ``ExtendedKalmanFilter`` with the same F(dt), Q(dt), R, state dimension,
     HJacobian and Hx (numpy), z as a column, started from our filter's first fix;
   - ckf, ckf-c: FilterPy's ``CubatureKalmanFilter`` with the same fx, hx, Q(dt), R and start;
   - ils, ds, dsrm: one ``scipy.optimize.least_squares`` per epoch (position, analytic Jacobian, started at the
     anchors' centroid); ils-c: the same with the common bias as a third unknown.

   One warm-up run, then ``--repeat`` runs per side; the medians are reported. ratio = peer / ours.
2. ``e2e``: `uwb localize --algo ckf-c` on a one-hour, 10 Hz, 4-anchor MCAP log (36,000 epochs, made with
   `uwb simulate -d DIR --anchors 4 --layout corners --duration 3600 --log-format mcap`) as a subprocess, wall
   time, against the floor: a decode-only pass over the same file with the same reader
   (``read_range_log``: MCAP records, JSON, epochs), in this process.
3. ``help``: `uwb --help` wall time (median of runs), with bytecode.
4. ``memory``: max RSS of the `uwb localize --algo ckf-c` subprocess on a one-minute and the one-hour log.
5. ``selfcal``: the batch self-calibration (docs/selfcal.md) on the paper scenario (3 anchors, Table 1
   errors): 10 minutes at 10 Hz (issue 8: "in a few seconds") and 20 s at 100 Hz (dense steps), both passes,
   noise propagation and covariance, with our LM/banded solver against the same problem solved by
   ``scipy.optimize.least_squares`` (trf, lsmr: ``solver="scipy"``); CPU time, one warm-up, then the two
   interleaved, median of 5 (10 min) / 3 (100 Hz); target (issue 18) >= 4x on the 10 min walk.

Numbers are printed, never asserted: a timing belongs here, not in the unit tests.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from uwbcli.cli.main import one_blas_thread  # noqa: E402

one_blas_thread()  # as `uwb` does, before numpy loads: every side of every comparison on one BLAS thread

import numpy as np  # noqa: E402
import perf_e2e  # noqa: E402

from uwbcli.algorithms import METHOD_NAMES, REGISTRY, Tuning, jit  # noqa: E402
from uwbcli.algorithms.cv_model import cv_process_noise, cv_transition  # noqa: E402
from uwbcli.localize import prepare_ranges  # noqa: E402
from uwbcli.model import RangeTable  # noqa: E402
from uwbcli.simulate import Scenario, layout_anchors, simulate_walk  # noqa: E402

PAPER_METHODS = ["ils", "ds", "dsrm", "ils-c", "ekf", "ekf-ec", "ekf-c", "ckf", "ckf-c"]
FILTER_PEER = {"ekf": "FilterPy EKF", "ekf-ec": "FilterPy EKF", "ekf-c": "FilterPy EKF",
               "ckf": "FilterPy CKF", "ckf-c": "FilterPy CKF"}


def uwb_command() -> list[str]:
    exe = Path(sys.executable).with_name("uwb")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "uwbcli.cli.main"]


def median_time(fn, repeat: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


# ---------------------------------------------------------------------------------------------- peers


def filterpy_ekf(est, t: np.ndarray, ranges: np.ndarray) -> None:
    """FilterPy's ExtendedKalmanFilter on our model, from our first fix (est has run: history[0])."""
    from filterpy.kalman import ExtendedKalmanFilter

    n, m = est.dim_x, ranges.shape[1]
    tn = est.tuning
    ax, ay = est.anchors[:, 0], est.anchors[:, 1]
    mode = est.bias_mode
    rows = np.arange(m)

    def HJacobian(x):
        dx = x[0, 0] - ax
        dy = x[2, 0] - ay
        rho = np.sqrt(dx * dx + dy * dy)
        H = np.zeros((m, n))
        H[:, 0] = dx / rho
        H[:, 2] = dy / rho
        if mode == "common":
            H[:, 4] = 1.0
        elif mode == "each":
            H[rows, 4 + rows] = 1.0
        return H

    def Hx(x):
        rho = np.sqrt((x[0, 0] - ax) ** 2 + (x[2, 0] - ay) ** 2)
        if mode == "common":
            rho = rho + x[4, 0]
        elif mode == "each":
            rho = rho + x[4:, 0]
        return rho.reshape(-1, 1)

    first = est.history[0]
    fp = ExtendedKalmanFilter(dim_x=n, dim_z=m)
    fp.x = first.x.reshape(-1, 1).copy()
    fp.P = first.P.copy()
    fp.R = np.eye(m) * tn.range_sigma_m ** 2
    k0 = int(np.searchsorted(t, first.t))
    for k in range(k0 + 1, len(t)):
        dt = t[k] - t[k - 1]
        fp.F = cv_transition(dt, n)
        fp.Q = cv_process_noise(dt, tn.accel_psd, n, tn.bias_walk)
        fp.predict()
        fp.update(ranges[k].reshape(-1, 1), HJacobian, Hx)


def filterpy_ckf(est, t: np.ndarray, ranges: np.ndarray) -> None:
    """FilterPy's CubatureKalmanFilter on our model, from our first fix."""
    from filterpy.kalman import CubatureKalmanFilter

    n, m = est.dim_x, ranges.shape[1]
    tn = est.tuning
    ax, ay = est.anchors[:, 0], est.anchors[:, 1]
    common = est.bias_mode == "common"

    def fx(x, dt):
        return np.dot(cv_transition(dt, n), x)

    def hx(x):  # x: one point (n,)
        rho = np.sqrt((x[0] - ax) ** 2 + (x[2] - ay) ** 2)
        return rho + x[4] if common else rho

    first = est.history[0]
    fp = CubatureKalmanFilter(dim_x=n, dim_z=m, dt=0.1, hx=hx, fx=fx)
    fp.x = first.x.reshape(-1, 1).copy()  # FilterPy keeps x as a column after predict
    fp.P = first.P.copy()
    fp.R = np.eye(m) * tn.range_sigma_m ** 2
    k0 = int(np.searchsorted(t, first.t))
    for k in range(k0 + 1, len(t)):
        dt = t[k] - t[k - 1]
        fp.Q = cv_process_noise(dt, tn.accel_psd, n, tn.bias_walk)
        fp.predict(dt=dt)
        fp.update(ranges[k].reshape(-1, 1))  # z as a column too, or y broadcasts to (m, m)


def least_squares_per_epoch(anchors: np.ndarray, ranges: np.ndarray, with_bias: bool) -> None:
    """One scipy.optimize.least_squares per epoch (analytic Jacobian, start: the anchors' centroid)."""
    from scipy.optimize import least_squares

    ax, ay = anchors[:, 0], anchors[:, 1]
    ones = np.ones((len(anchors), 1))

    def residual(p, r):
        d = np.sqrt((p[0] - ax) ** 2 + (p[1] - ay) ** 2)
        return d + p[2] - r if with_bias else d - r

    def jacobian(p, r):
        dx, dy = p[0] - ax, p[1] - ay
        d = np.sqrt(dx * dx + dy * dy)
        J = np.column_stack([dx / d, dy / d])
        return np.hstack([J, ones]) if with_bias else J

    x0 = np.append(anchors.mean(axis=0), 0.0) if with_bias else anchors.mean(axis=0)
    for r in ranges:
        least_squares(residual, x0, jac=jacobian, args=(r,))


# ---------------------------------------------------------------------------------------------- sections


def methods_table(duration: float, repeat: int, seed: int) -> list[dict]:
    sim = simulate_walk(Scenario(anchors=layout_anchors(4, "corners"), duration_s=duration, seed=seed))
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site)
    t, ranges, anchors = prep.t, prep.ranges, prep.anchors_xy
    n = len(t)
    tuning = Tuning()
    jit.compile_kernels()  # numba installed: the compiled filters (a 600-epoch run alone would stay plain)
    print(f"methods: simulated walk, 4 anchors (corners), {duration:.0f} s at 10 Hz = {n} epochs, seed {seed}; "
          f"median of {repeat} runs after a warm-up")
    lsq = {}
    for with_bias in (False, True):
        lsq[with_bias] = median_time(lambda wb=with_bias: least_squares_per_epoch(anchors, ranges, wb), repeat) / n
    results = []
    for name in [m for m in PAPER_METHODS if m in METHOD_NAMES]:
        cls = REGISTRY[name]

        def ours(cls=cls):
            cls(anchors, tuning, prep.anchor_ids).run(t, ranges)

        ours_s = median_time(ours, repeat) / n
        if name in FILTER_PEER:
            est = cls(anchors, tuning, prep.anchor_ids)
            est.run(t, ranges)
            peer_fn = filterpy_ekf if name.startswith("ekf") else filterpy_ckf
            k0 = int(np.searchsorted(t, est.history[0].t))
            peer_s = median_time(lambda peer_fn=peer_fn, est=est: peer_fn(est, t, ranges), repeat) / max(1, n - k0 - 1)
            peer = FILTER_PEER[name]
            target = 3.0
        else:
            peer_s = lsq[name == "ils-c"]
            peer = "least_squares/epoch" + (" (+bias)" if name == "ils-c" else "")
            target = 30.0
        results.append({"method": name, "ours_us": ours_s * 1e6, "peer": peer, "peer_us": peer_s * 1e6,
                        "ratio": peer_s / ours_s, "target": target})
    print(f"{'method':8s} {'ours us/epoch':>14s} {'peer':>28s} {'peer us/epoch':>14s} {'ratio':>7s} {'target':>7s}")
    for r in results:
        ok = "ok" if r["ratio"] >= r["target"] else "MISSED"
        print(f"{r['method']:8s} {r['ours_us']:14.1f} {r['peer']:>28s} {r['peer_us']:14.1f} {r['ratio']:7.1f} "
              f"{'>=' + format(r['target'], '.0f') + 'x':>7s} {ok}")
    return results


def make_logs(workdir: Path) -> dict[str, Path]:
    """The one-hour and one-minute 4-anchor MCAP logs (made with `uwb simulate`), and their site."""
    out = {}
    for name, duration in (("hour", 3600), ("minute", 60)):
        d = workdir / name
        if not (d / "walk.mcap").exists():
            subprocess.run(uwb_command() + ["simulate", "-d", str(d), "--anchors", "4", "--layout", "corners",
                                            "--duration", str(duration), "--log-format", "mcap"],
                           check=True, capture_output=True)
        out[name] = d
    return out


def _find(d: Path, suffix: str) -> Path:
    for name in ("walk" + suffix, "site.json" if suffix == ".json" else ""):
        if name and (d / name).exists():
            return d / name
    return sorted(p for p in d.iterdir() if p.name.endswith(suffix))[0]


def decode_floor(log: Path) -> float:
    from uwbcli.io.rangelog import read_range_log

    count = 0
    for _ in read_range_log(str(log)):
        count += 1
    return count


def end_to_end(logs: dict[str, Path], repeat: int) -> dict:
    """`uwb localize --algo ckf-c` on the one-hour log against two floors of the same file and reader: the
    decode-only pass in this (warm) process, and a decode-only process (interpreter start and imports included,
    as the `uwb` process has them). Runs are interleaved (floor, localize, floor, ...) so that load changes on a
    shared machine hit both sides alike; medians are reported."""
    import time

    d = logs["hour"]
    log, site = _find(d, ".mcap"), _find(d, "site.json")
    epochs = decode_floor(log)
    out = d / "track.csv"
    cmd = uwb_command() + ["localize", str(log), "--site", str(site), "--algo", "ckf-c", "-o", str(out)]
    decode_cmd = [sys.executable, "-c", "import sys\nfrom uwbcli.io.rangelog import read_range_log\n"
                  "for _ in read_range_log(sys.argv[1]):\n    pass", str(log)]
    floors, procs, walls = [], [], []
    subprocess.run(cmd, check=True, capture_output=True)  # warm-up (page cache, bytecode)
    for _ in range(max(3, repeat)):
        start = time.perf_counter()
        decode_floor(log)
        floors.append(time.perf_counter() - start)
        start = time.perf_counter()
        subprocess.run(decode_cmd, check=True, capture_output=True)
        procs.append(time.perf_counter() - start)
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        walls.append(time.perf_counter() - start)
    floor, proc, wall = statistics.median(floors), statistics.median(procs), statistics.median(walls)
    print(f"e2e: `uwb localize --algo ckf-c` on {log.name} ({epochs} epochs, {log.stat().st_size / 1e6:.1f} MB): "
          f"{wall:.2f} s; decode-only floor in process {floor:.2f} s (ratio {wall / floor:.2f}), as a process "
          f"{proc:.2f} s (ratio {wall / proc:.2f}); target <= 5; medians of {len(walls)} interleaved runs")
    return {"epochs": epochs, "wall_s": wall, "floor_s": floor, "floor_process_s": proc, "ratio": wall / floor,
            "ratio_process": wall / proc}


def help_time(runs: int) -> float:
    """`uwb --help` wall time, with bytecode (:func:`perf_e2e.use_bytecode`; the warm-up run writes it)."""
    cmd = uwb_command() + ["--help"]
    env = dict(os.environ)
    times = []
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=env)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(f"help: `uwb --help` (with bytecode) median of {runs} runs {med * 1000:.0f} ms (min "
          f"{min(times) * 1000:.0f} ms, max {max(times) * 1000:.0f} ms; target < 300 ms)")
    return med


def max_rss_mb(cmd: list[str], env: dict[str, str] | None = None) -> float:
    """Max RSS (MB) of one child process (run in a fresh Python so RUSAGE_CHILDREN sees only it)."""
    probe = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, capture_output=True); "
             "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    r = subprocess.run([sys.executable, "-c", probe] + cmd, check=True, capture_output=True, text=True, env=env)
    return int(r.stdout.strip()) / 1024.0


def memory(logs: dict[str, Path]) -> dict:
    """Max RSS on the one-minute log (plain kernels: it is below jit.MIN_EPOCHS; and compiled, as the one-hour
    log runs them: ``UWB_JIT_MIN_EPOCHS=0``) and on the one-hour log; the growth with the log's length is
    hour - minute compiled (numba and LLVM alone take about 90 MB)."""
    res = {}
    for label, name, env in (("minute", "minute", None), ("minute compiled", "minute",
                                                           dict(os.environ, UWB_JIT_MIN_EPOCHS="0")),
                             ("hour", "hour", None)):
        d = logs[name]
        cmd = uwb_command() + ["localize", str(_find(d, ".mcap")), "--site", str(_find(d, "site.json")),
                               "--algo", "ckf-c", "-o", str(d / "track.csv")]
        res[label] = max_rss_mb(cmd, env)
    print(f"memory: `uwb localize --algo ckf-c` max RSS: one-minute log {res['minute']:.1f} MB (plain kernels), "
          f"{res['minute compiled']:.1f} MB compiled; one-hour log {res['hour']:.1f} MB; growth "
          f"{res['hour'] - res['minute compiled']:.1f} MB (target <= 20 MB)")
    return res


def environment() -> None:
    import platform

    import filterpy
    import mcap
    import scipy

    model = ""
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    print(f"machine: {model or platform.processor()}, {os.cpu_count()} cores; Python {platform.python_version()}, "
          f"numpy {np.__version__}, scipy {scipy.__version__}, filterpy {filterpy.__version__}, "
          f"mcap {getattr(mcap, '__version__', '?')}; OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE')}")
    try:
        from threadpoolctl import threadpool_info

        for lib in threadpool_info():
            print(f"  blas: {lib.get('internal_api')} {lib.get('version')} {lib.get('architecture')} "
                  f"threads={lib.get('num_threads')}")
    except ImportError:  # no threadpoolctl: numpy's own build report (the kernel it runs is chosen at load)
        blas = np.show_config(mode="dicts").get("Build Dependencies", {}).get("blas", {})
        print(f"  blas: {blas.get('name')} {blas.get('version')}: {blas.get('openblas configuration', '')}")


def selfcal_table() -> list[dict]:
    """Ours (LM, banded Cholesky) against ``solver="scipy"`` on each log: CPU time of this process (one BLAS thread,
    so wall time when idle; CPU time is what a loaded machine does not inflate), one warm-up each, then the two
    interleaved (ours, scipy, ours, ...), medians; ratio = scipy / ours."""
    from uwbcli.algorithms.selfcal import self_calibrate

    print("selfcal: paper scenario (3 anchors, Table 1 errors), linear loss; CPU seconds per whole log, median of "
          "5 (10 min) / 3 (100 Hz), interleaved")
    print(f"{'log':26s} {'epochs':>7s} {'ours s':>8s} {'scipy trf/lsmr s':>17s} {'ratio':>7s} {'target':>9s}")
    results = []
    for label, kw, repeat in (("10 min at 10 Hz", {"duration_s": 600.0}, 5),
                              ("20 s at 100 Hz", {"duration_s": 20.0, "rate_hz": 100.0}, 3)):
        sim = simulate_walk(Scenario(seed=1, **kw))
        table = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
        anchors = sim.site.anchor_xy()
        runs: dict[str, list[float]] = {"lm": [], "scipy": []}
        for k in range(repeat + 1):
            for solver in ("lm", "scipy"):
                t0 = time.process_time()
                self_calibrate(table.t, table.ranges, anchors, Tuning(), solver=solver)
                if k:  # the first of each: warm-up
                    runs[solver].append(time.process_time() - t0)
        times = {solver: statistics.median(v) for solver, v in runs.items()}
        ratio = times["scipy"] / times["lm"]
        dense = label.startswith("20")  # no target; the 10 min walk: issue 18's ratio and issue 8's < 5 s
        target, ok = ("-", "") if dense else (">= 4x", "ok" if ratio >= 4.0 and times["lm"] < 5.0 else "MISSED")
        print(f"{label:26s} {len(table):7d} {times['lm']:8.2f} {times['scipy']:17.2f} {ratio:7.1f} {target:>9s} {ok}")
        results.append({"log": label, "epochs": len(table), "ours_s": times["lm"], "scipy_s": times["scipy"]})
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default="methods,gn,pipeline,startup,memory,selfcal,threads",
                    help="comma-separated sections (also: e2e, help)")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of simulated walk for the table")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--workdir", default=None, help="where the one-hour log is kept (default: a temp dir)")
    args = ap.parse_args()
    sections = set(args.only.split(","))
    began = time.perf_counter()
    print("the default sections take about 2-3 minutes on 2 idle cores (2 min 9 s on 2026-12-20), several times "
          "that on a loaded machine, and about a minute more when the compiled kernels are built first", flush=True)
    if perf_e2e.use_bytecode():  # every `uwb` process below reads bytecode,
        print("PYTHONDONTWRITEBYTECODE is unset for the processes timed here: a user's install has bytecode "
              "(pip writes it); with it set, every `uwb` process compiles its modules from source (~0.1 s)")
    environment()
    building = 0.0
    if jit.ENABLED and sections & {"e2e", "memory", "pipeline", "startup", "selfcal"}:  # warm-up: the timed runs
        from uwbcli.algorithms import exports  # bind the ahead-of-time kernels, built here the first time only

        if not exports.kernels_path().is_file():
            print("building the compiled kernels first (about a minute of CPU, once per version of the sources; "
                  "not part of any figure)", flush=True)
        started = time.perf_counter()
        jit.build_kernels()
        building = time.perf_counter() - started
    if "methods" in sections:
        methods_table(args.duration, args.repeat, args.seed)
    if "gn" in sections:
        perf_e2e.gauss_newton_peer(args.repeat, args.seed)
    if sections & {"e2e", "memory", "pipeline", "startup", "threads"}:
        tmp = None
        if args.workdir:
            workdir = Path(args.workdir)
            workdir.mkdir(parents=True, exist_ok=True)
        else:
            workdir = Path(tmp := tempfile.mkdtemp(prefix="uwb-perf-"))
        try:
            logs = make_logs(workdir)
            if "e2e" in sections:
                end_to_end(logs, max(1, min(args.repeat, 3)))
            if "memory" in sections:
                memory(logs)
            if "pipeline" in sections:
                perf_e2e.pipeline(logs, max(2, min(args.repeat, 3)))
            if "startup" in sections:
                perf_e2e.startup(workdir, 7)
            if "threads" in sections:
                perf_e2e.threads(workdir, 2)
        finally:
            if tmp:
                shutil.rmtree(tmp, ignore_errors=True)
    if "help" in sections:
        help_time(15)
    if "selfcal" in sections:
        selfcal_table()
    total = time.perf_counter() - began
    once = f" ({building:.0f} s of it building the kernels, once)" if building >= 1 else ""
    print(f"perf.py: {total:.0f} s{once}")


if __name__ == "__main__":
    main()
