"""Issue 18's whole-process figures, for benchmarks/perf.py (``--only pipeline,startup,threads``).

* ``pipeline``: `uwb localize` per *extra* epoch, (time on the one-hour log - time on the one-minute log) /
  (36,000 - 600) epochs, so start-up and imports cancel, for ekf-c and ckf-c with CSV in / CSV out and MCAP
  in / MCAP out, against FilterPy's bare EKF / CKF step timed in this process on the first 6,000 epochs of the
  same hour log (what perf.py's methods table runs); and the whole MCAP run against a decode-only process.
  Every subprocess pair is interleaved (hour, minute, hour, minute, ...) so load changes hit both sides.
  Then MCAP in / MCAP out with the output options (:data:`MCAP_OPTIONS`: lz4, no compression, no Foxglove
  topics, both) over CSV in / CSV out, the hour/minute pair only, and each track's size.
  Beside it: the marginal cost with both on the compiled path (the minute also run with
  ``UWB_JIT_MIN_EPOCHS=0``, interleaved; with the ahead-of-time kernels built, as perf.py's warm-up does, the
  minute binds them at the default thresholds anyway), the fixed cost of that path (the minute compiled less
  the minute plain) and the largest fixed cost the target allows (:func:`_same_path`).
* ``startup``: `uwb localize --help` and a 10-epoch `uwb localize` (ils, ekf-c, ckf-c), medians, with bytecode,
  beside the floors (`python -c pass`, `import numpy, click`) and a plain (non-editable) install's figures.
* ``threads``: `uwb calibrate --from-walk` on a 10-minute walk with the one-thread default against
  ``OPENBLAS_NUM_THREADS=2`` (numpy's default on this 2-core machine before), interleaved.
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

FORMATS = (("csv", "csv"), ("mcap", "mcap"))


def _uwb() -> list[str]:
    exe = Path(sys.executable).with_name("uwb")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "uwbcli.cli.main"]


CPU: dict[tuple[str, ...], list[float]] = {}  # command -> CPU seconds (user + sys) of each run


def _wall(cmd: list[str], env: dict[str, str] | None = None) -> float:
    """Wall seconds of one run of ``cmd``; its CPU seconds go to :data:`CPU` (on a loaded machine wall time
    includes waiting for a core, CPU time much less so)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    key = tuple(cmd) + tuple(sorted((env or {}).items()) if env is not os.environ else ())
    CPU.setdefault(key, []).append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    return wall


def _cpu(cmd: list[str], env: dict[str, str] | None = None) -> float:
    """The median CPU seconds of the runs of ``cmd`` so far (warm-up excluded when there are more)."""
    key = tuple(cmd) + tuple(sorted((env or {}).items()) if env is not os.environ else ())
    runs = CPU.get(key, [0.0])
    return statistics.median(runs[1:] if len(runs) > 1 else runs)


def make_csv_logs(logs: dict[str, Path]) -> None:
    """walk.csv beside each walk.mcap (`uwb convert`, the same epochs)."""
    for d in logs.values():
        if not (d / "walk.csv").exists():
            subprocess.run(_uwb() + ["convert", str(d / "walk.mcap"), "-o", str(d / "walk.csv")], check=True,
                           capture_output=True)


def filterpy_per_epoch(log: Path, site: Path, repeat: int) -> dict[str, float]:
    """FilterPy's bare EKF / CKF step (s per epoch) on the first 6,000 epochs of ``log`` (perf.py's peers)."""
    import perf  # the peers live there

    from uwbcli.algorithms import REGISTRY, Tuning
    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.site import read_site
    from uwbcli.localize import prepare_ranges
    from uwbcli.model import RangeTable

    epochs = []
    for epoch in read_range_log(str(log)):
        epochs.append(epoch)
        if len(epochs) == 6000:
            break
    prep = prepare_ranges(RangeTable.from_epochs(epochs), read_site(str(site)))
    t, ranges, anchors = prep.t, prep.ranges, prep.anchors_xy
    out = {}
    for name, peer in (("ekf-c", perf.filterpy_ekf), ("ckf-c", perf.filterpy_ckf)):
        est = REGISTRY[name](anchors, Tuning(), prep.anchor_ids)
        est.run(t, ranges)
        k0 = int(np.searchsorted(t, est.history[0].t))
        out[name] = perf.median_time(lambda est=est, peer=peer: peer(est, t, ranges), repeat) / (len(t) - k0 - 1)
    return out


def pipeline(logs: dict[str, Path], repeat: int) -> dict:
    make_csv_logs(logs)
    hour, minute = logs["hour"], logs["minute"]
    n_hour, n_minute = 36000, 600
    peers = filterpy_per_epoch(hour / "walk.mcap", hour / "site.json", max(1, repeat))
    print(f"pipeline: `uwb localize` per extra epoch ((1 h - 1 min) / {n_hour - n_minute} epochs), medians of "
          f"{repeat} interleaved runs; FilterPy bare step on 6000 epochs of the same log: EKF "
          f"{peers['ekf-c'] * 1e6:.1f} us, CKF {peers['ckf-c'] * 1e6:.1f} us")
    results: dict = {"peers_us": {k: v * 1e6 for k, v in peers.items()}}
    per_epoch: dict[tuple[str, str, str], float] = {}
    compiled = dict(os.environ, UWB_JIT_MIN_EPOCHS="0")  # the minute log on the hour's (compiled) path too
    # with the AOT module built (perf.py's warm-up) the minute is compiled at the default thresholds already;
    # the fixed cost of the compiled path is then the minute against the minute plain
    plain = dict(os.environ, UWB_JIT_MIN_EPOCHS="1000000000", UWB_AOT_MIN_EPOCHS="1000000000")
    for algo in ("ekf-c", "ckf-c"):
        for fin, fout in FORMATS:
            cmds = {name: _uwb() + ["localize", str(d / f"walk.{fin}"), "--site", str(d / "site.json"), "--algo",
                                    algo, "-o", str(d / f"track.{fout}")] for name, d in (("hour", hour),
                                                                                         ("minute", minute))}
            _wall(cmds["hour"])  # warm-up (page cache, numba's cache)
            _wall(cmds["minute"], compiled)
            envs = {"hour": None, "minute": None, "compiled": compiled, "plain": plain}
            walls: dict[str, list[float]] = {name: [] for name in envs}
            for _ in range(repeat):
                for name, env in envs.items():
                    walls[name].append(_wall(cmds["hour" if name == "hour" else "minute"], env))
            h, m = statistics.median(walls["hour"]), statistics.median(walls["minute"])
            us = (h - m) / (n_hour - n_minute) * 1e6
            cpu_us = (_cpu(cmds["hour"]) - _cpu(cmds["minute"])) / (n_hour - n_minute) * 1e6
            per_epoch[(algo, fin, fout)] = us
            target = 8.0 if algo == "ekf-c" else 30.0
            ratio = peers[algo] * 1e6 / us
            print(f"  {algo} {fin}->{fout}: 1 h {h:.2f} s, 1 min {m:.2f} s: {us:.1f} us per extra epoch "
                  f"(CPU {cpu_us:.1f} us); FilterPy / ours = {ratio:.1f} (target >= {target:.0f})")
            results[f"{algo} {fin}->{fout}"] = {"hour_s": h, "minute_s": m, "us_per_epoch": us, "ratio": ratio,
                                                "cpu_us_per_epoch": cpu_us,
                                                **_same_path(cmds, compiled, plain, walls, peers[algo] / target)}
        mcap = per_epoch[(algo, "mcap", "mcap")] / per_epoch[(algo, "csv", "csv")]
        print(f"  {algo}: MCAP in/out over CSV in/out per epoch: {mcap:.2f} (target <= 1.3); the track "
              f"{(hour / 'track.mcap').stat().st_size / 1e6:.1f} MB")
        results[f"{algo} mcap/csv"] = mcap
        results.update(mcap_options(algo, hour, minute, repeat, per_epoch[(algo, "csv", "csv")],
                                    results[f"{algo} csv->csv"]["cpu_us_per_epoch"]))
    decode = [sys.executable, "-c", "import sys\nfrom uwbcli.io.rangelog import read_range_log\n"
              "for _ in read_range_log(sys.argv[1]):\n    pass", str(hour / "walk.mcap")]
    run = _uwb() + ["localize", str(hour / "walk.mcap"), "--site", str(hour / "site.json"), "--algo", "ekf-c",
                    "-o", str(hour / "track.mcap")]
    floors, walls = [], []
    for _ in range(repeat):
        floors.append(_wall(decode))
        walls.append(_wall(run))
    f, w = statistics.median(floors), statistics.median(walls)
    print(f"  whole ekf-c run on the 1 h MCAP (MCAP out) {w:.2f} s against a decode-only process {f:.2f} s: "
          f"{w / f:.2f} (target <= 2); CPU {_cpu(run):.2f} s against {_cpu(decode):.2f} s: "
          f"{_cpu(run) / max(_cpu(decode), 1e-9):.2f}")
    results["whole_over_decode"] = w / f
    return results


MCAP_OPTIONS = {"lz4": ["--mcap-compression", "lz4"], "none": ["--mcap-compression", "none"],
                "no-foxglove": ["--no-foxglove"], "no-foxglove none": ["--no-foxglove", "--mcap-compression", "none"]}


def mcap_options(algo: str, hour: Path, minute: Path, repeat: int, csv_us: float, csv_cpu_us: float) -> dict:
    """`uwb localize` MCAP in (the zstd walk.mcap users have) / MCAP out with each of :data:`MCAP_OPTIONS`, per
    extra epoch (hour and minute interleaved, at the default thresholds), over CSV in/out's figures (wall and
    CPU) of this run; and the hour's track size."""
    out = {}
    for name, extra in MCAP_OPTIONS.items():
        track = f"track-{name.replace(' ', '-')}.mcap"
        cmds = {k: _uwb() + ["localize", str(d / "walk.mcap"), "--site", str(d / "site.json"), "--algo", algo,
                             "-o", str(d / track), *extra] for k, d in (("hour", hour), ("minute", minute))}
        _wall(cmds["hour"])  # warm-up
        walls: dict[str, list[float]] = {"hour": [], "minute": []}
        for _ in range(repeat):
            for k in walls:
                walls[k].append(_wall(cmds[k]))
        us = (statistics.median(walls["hour"]) - statistics.median(walls["minute"])) / (36000 - 600) * 1e6
        cpu_us = (_cpu(cmds["hour"]) - _cpu(cmds["minute"])) / (36000 - 600) * 1e6
        size = (hour / track).stat().st_size
        print(f"    {algo} mcap->mcap {' '.join(extra)}: {us:.1f} us per extra epoch (CPU {cpu_us:.1f}), "
              f"{us / csv_us:.2f} x CSV in/out (CPU {cpu_us / csv_cpu_us:.2f}; target <= 1.3); the track "
              f"{size / 1e6:.1f} MB")
        out[f"{algo} mcap/csv {name}"] = {"us_per_epoch": us, "cpu_us_per_epoch": cpu_us, "ratio": us / csv_us,
                                          "cpu_ratio": cpu_us / csv_cpu_us, "bytes": size}
    return out


def _same_path(cmds: dict[str, list[str]], compiled: dict[str, str], plain: dict[str, str],
               walls: dict[str, list[float]], budget_s: float) -> dict[str, float]:
    """Beside the issue's figure (the hour compiled; the minute at the default thresholds: compiled when the
    AOT module is built, as perf.py's warm-up does, else plain): (a) the marginal cost of an epoch with both runs
    compiled (``UWB_JIT_MIN_EPOCHS=0`` on the minute too; the hour compiles either way), (b) the fixed cost of
    the compiled path (the minute compiled less the minute plain: ``UWB_JIT_MIN_EPOCHS`` and
    ``UWB_AOT_MIN_EPOCHS`` above it) and (c) the largest such fixed cost the target allows: with the minute
    plain the figure is (a) + (b) / 35,400, so it meets ``budget_s`` an epoch (FilterPy's step / the target
    ratio) only when (b) <= 35,400 x (budget - (a)). Wall medians, as the figure and FilterPy's step (CPU
    medians in brackets: on a loaded machine the wall figures include waiting for a core)."""
    extra = 36000 - 600
    hour, minute, minute_c = (statistics.median(walls[name]) for name in ("hour", "plain", "compiled"))
    marginal, fixed = (hour - minute_c) / extra, minute_c - minute
    cpu_hour, cpu_minute = _cpu(cmds["hour"]), _cpu(cmds["minute"], plain)
    cpu_minute_c = _cpu(cmds["minute"], compiled)
    cpu_marginal, cpu_fixed = (cpu_hour - cpu_minute_c) / extra, cpu_minute_c - cpu_minute
    allowed = extra * (budget_s - marginal)
    print(f"    (a) both compiled: {marginal * 1e6:.1f} us per extra epoch (CPU {cpu_marginal * 1e6:.1f}); (b) fixed "
          f"cost of the compiled path (600 epochs compiled - plain): {fixed:.3f} s (CPU {cpu_fixed:.3f}); (c) the "
          f"target ({budget_s * 1e6:.1f} us an epoch) allows (b) <= {extra:,} x ({budget_s * 1e6:.1f} - "
          f"{marginal * 1e6:.1f}) us = {allowed:.2f} s")
    return {"us_marginal_compiled": marginal * 1e6, "fixed_s": fixed, "allowed_fixed_s": allowed,
            "cpu_us_marginal_compiled": cpu_marginal * 1e6, "cpu_fixed_s": cpu_fixed}
def use_bytecode() -> bool:
    """Unset ``PYTHONDONTWRITEBYTECODE`` for every process timed from here on (perf.py does it first), so that a
    process loads (and, the first time, writes) uwbcli's bytecode, as a user's install does (pip writes it);
    with the variable set every `uwb` process compiles its ~57 modules from source (about 116 ms). True if it
    was set."""
    return os.environ.pop("PYTHONDONTWRITEBYTECODE", None) is not None


def plain_install(env: dict[str, str]) -> tuple[list[str], dict[str, str]]:
    """The `uwb` script run as a plain install (`pip install .`) runs it, without the editable install's import
    finder (its ``.pth`` costs ~18 ms per process): ``python -S`` with the source tree and site-packages on
    ``PYTHONPATH`` (``-S`` also skips ``site`` itself, about 1-2 ms that a plain install still pays)."""
    import sysconfig

    import uwbcli

    root = str(Path(uwbcli.__file__).resolve().parents[1])
    script = ("import re, sys\nfrom uwbcli.cli.main import main\n"
              "sys.argv[0] = re.sub(r'(-script\\.pyw|\\.exe)?$', '', sys.argv[0])\nsys.exit(main())")
    path = os.pathsep.join([root, sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    return [sys.executable, "-S", "-c", script], dict(env, PYTHONPATH=path)


def startup(site_dir: Path, runs: int) -> dict:
    """`uwb localize --help` and a 10-epoch localize, medians of ``runs``, with bytecode (:func:`use_bytecode`;
    the warm-up run writes it), beside the floors (`python -c pass`, `import numpy, click` with one BLAS thread
    as `uwb` has) and, for the two targets, the same commands without the editable finder (:func:`plain_install`)."""
    from uwbcli.cli.main import one_blas_thread

    small = site_dir / "ten_epochs"
    env = dict(os.environ)
    if not (small / "walk.csv").exists():
        subprocess.run(_uwb() + ["simulate", "-d", str(small), "--anchors", "4", "--layout", "corners",
                                 "--duration", "1", "--log-format", "csv"], check=True, capture_output=True, env=env)
    localize = ["localize", str(small / "walk.csv"), "--site", str(small / "site.json"), "-o", str(small / "track.csv")]
    plain, plain_env = plain_install(env)
    cmds: dict[str, tuple[list[str], dict[str, str]]] = {"localize --help": (_uwb() + ["localize", "--help"], env)}
    for algo in ("ils", "ekf-c", "ckf-c"):
        cmds[f"10-epoch {algo}"] = (_uwb() + localize + ["--algo", algo], env)
    cmds["localize --help, plain install"] = (plain + ["localize", "--help"], plain_env)
    cmds["10-epoch ekf-c, plain install"] = (plain + localize + ["--algo", "ekf-c"], plain_env)
    # and the neighbours (no target): the group's help, bench's, a bench run
    cmds["--help"] = (_uwb() + ["--help"], env)
    cmds["bench --help"] = (_uwb() + ["bench", "--help"], env)
    cmds["10-epoch bench"] = (_uwb() + ["bench", str(small / "walk.csv"), "--site", str(small / "site.json"), "--truth",
                                        str(small / "truth.csv"), "--algo", "ils,ekf-c,ckf-c"], env)
    floors = {"python -c pass": [sys.executable, "-c", "pass"],
              "python -c 'import numpy, click'": [sys.executable, "-c", "import numpy, click"]}
    floor_env = dict(env)
    one_blas_thread(floor_env)  # as `uwb` loads numpy: with its default threads OpenBLAS spins them at load
    for name, cmd in floors.items():
        cmds[name] = (cmd, floor_env)
    out = {}
    times: dict[str, list[float]] = {name: [] for name in cmds}
    for cmd, cmd_env in cmds.values():
        _wall(cmd, cmd_env)  # warm-up: writes the bytecode, fills the page cache
    for _ in range(runs):
        for name, (cmd, cmd_env) in cmds.items():
            times[name].append(_wall(cmd, cmd_env))
    print(f"startup: medians of {runs} interleaved runs, with bytecode (PYTHONDONTWRITEBYTECODE unset, written by a "
          "warm-up run), editable install unless said")
    for name, values in times.items():
        out[name] = statistics.median(values)
        target = {"localize --help": "; target <= 80 ms"}.get(name.split(",")[0], "; target <= 150 ms"
                                                               if "epoch " in name and "bench" not in name else "")
        label = name if name in floors else f"`uwb {name}`"
        print(f"startup: {label} {out[name] * 1000:.0f} ms (min {min(values) * 1000:.0f}; "
              f"CPU {_cpu(*cmds[name]) * 1000:.0f} ms{target})")
    print("startup: (a bare `python -c pass` takes about 15-20 ms when the machine is idle)")
    return out


def threads(workdir: Path, repeat: int) -> dict:
    d = workdir / "ten_minutes"
    if not (d / "walk.mcap").exists():
        subprocess.run(_uwb() + ["simulate", "-d", str(d), "--duration", "600", "--log-format", "mcap", "--seed",
                                 "1"], check=True, capture_output=True)
    cmd = _uwb() + ["calibrate", "--from-walk", str(d / "walk.mcap"), "--site", str(d / "site.json"), "-o",
                    str(d / "cal.json")]
    base = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS") and k != "UWB_THREADS"}
    envs = {"one thread (default)": base, "OPENBLAS_NUM_THREADS=2": dict(base, OPENBLAS_NUM_THREADS="2")}
    times: dict[str, list[float]] = {name: [] for name in envs}
    _wall(cmd, base)
    for _ in range(repeat):
        for name, env in envs.items():
            times[name].append(_wall(cmd, env))
    med = {name: statistics.median(v) for name, v in times.items()}
    one, two = med["one thread (default)"], med["OPENBLAS_NUM_THREADS=2"]
    cpu1, cpu2 = _cpu(cmd, base), _cpu(cmd, envs["OPENBLAS_NUM_THREADS=2"])
    print(f"threads: `uwb calibrate --from-walk` on 10 min (6000 epochs): one thread {one:.2f} s, two {two:.2f} s "
          f"(x{two / one:.2f}); CPU {cpu1:.2f} s against {cpu2:.2f} s (x{cpu2 / cpu1:.2f}); medians of {repeat} "
          "interleaved runs")
    return med


def batched_gauss_newton(anchors: np.ndarray, ranges: np.ndarray, with_bias: bool, iterations: int = 10
                         ) -> np.ndarray:
    """The issue's plain peer: Gauss-Newton for every epoch at once from the anchors' centroid (einsum normal
    equations, ``det`` for the singular ones, batched ``solve``), no robust loss, no integrity test."""
    n, m = ranges.shape
    k = 3 if with_bias else 2
    x = np.zeros((n, k))
    x[:, :2] = anchors.mean(axis=0)
    valid = np.isfinite(ranges)
    r = np.where(valid, ranges, 0.0)
    w = valid.astype(float)
    for _ in range(iterations):
        dx, dy = x[:, :1] - anchors[:, 0], x[:, 1:2] - anchors[:, 1]
        rho = np.sqrt(dx * dx + dy * dy)
        H = np.empty((n, m, k))
        H[..., 0], H[..., 1] = dx / rho, dy / rho
        pred = rho
        if with_bias:
            H[..., 2] = 1.0
            pred = rho + x[:, 2:3]
        A = np.einsum("nmi,nm,nmj->nij", H, w, H)
        g = np.einsum("nmi,nm->ni", H, (r - pred) * w)
        ok = np.abs(np.linalg.det(A)) > 1e-12
        step = np.zeros_like(x)
        step[ok] = np.linalg.solve(A[ok], g[ok][..., None])[..., 0]
        x += step
    return x


def gauss_newton_peer(repeat: int, seed: int = 7) -> dict:
    """ils and ils-c (``Estimator.run``) against :func:`batched_gauss_newton` on perf.py's methods walk, and
    ds, dsrm on the same walk. Each method and the peer run in turn (ours, peer, ours, peer, ...), timed in
    process CPU time: on a shared, loaded machine wall time mostly measures the other processes. Reported: the
    median of each and the median of the per-pair ratios."""
    from uwbcli.algorithms import REGISTRY, Tuning
    from uwbcli.localize import prepare_ranges
    from uwbcli.model import RangeTable
    from uwbcli.simulate import Scenario, layout_anchors, simulate_walk

    sim = simulate_walk(Scenario(anchors=layout_anchors(4, "corners"), duration_s=60.0, seed=seed))
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site)
    t, ranges, anchors = prep.t, prep.ranges, prep.anchors_xy
    runs = max(repeat, 5)

    def cpu(fn) -> float:
        t0 = time.process_time()
        fn()
        return time.process_time() - t0

    out = {}
    # the defaults, then the paper's plain ILS / ILS-C (``--robust none``: no robust loss, no consensus restarts;
    # the integrity test and the covariance stay), the peer's own work plus that test
    for name, loss in (("ils", None), ("ils-c", None), ("ds", None), ("dsrm", None), ("ils", "none"),
                       ("ils-c", "none")):
        with_bias = name == "ils-c"

        def ours(name=name, loss=loss):
            REGISTRY[name](anchors, Tuning(robust_loss=loss), prep.anchor_ids).run(t, ranges)

        def peer(with_bias=with_bias):
            batched_gauss_newton(anchors, ranges, with_bias)

        ours(), peer()  # warm-up
        pairs = [(cpu(ours), cpu(peer)) for _ in range(runs)]
        mine = statistics.median(a for a, _ in pairs) / len(t) * 1e6
        theirs = statistics.median(b for _, b in pairs) / len(t) * 1e6
        ratio = statistics.median(a / b for a, b in pairs)
        label = name if loss is None else f"{name} --robust {loss}"
        out[label] = (mine, theirs, ratio)
        target = " (target <= 1.5x)" if name.startswith("ils") else ""
        print(f"gn: {label} {mine:.1f} us/epoch against a plain batched numpy Gauss-Newton (10 iterations"
              f"{', with bias' if with_bias else ''}) {theirs:.1f} us/epoch: {ratio:.2f}x{target} "
              f"(CPU time, median of {runs} pairs)")
        if name.startswith("ils"):
            passes, epoch_iterations = ils_work(ours)
            print(f"gn: {label} work: {passes} batched Gauss-Newton iterations over {epoch_iterations:,} "
                  f"epoch-iterations (the working sets' sizes); the peer's 10 over {10 * len(t):,}")
    return out


def ils_work(run: Callable[[], None]) -> tuple[int, int]:
    """The batched Gauss-Newton iterations one ILS ``run`` makes and the epochs they iterate (the sum of the
    working sets' sizes, dead epochs not yet packed out included): every iterate solves its normal equations
    once (``geometry.solve_normal_into``), so a counting wrapper sees them all."""
    from uwbcli.algorithms import gauss_newton as ils

    sizes: list[int] = []
    solve = ils.solve_normal_into

    def counting(A: np.ndarray, g: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sizes.append(g.shape[1])
        return solve(A, g, dx)

    ils.solve_normal_into = counting
    try:
        run()
    finally:
        ils.solve_normal_into = solve
    return len(sizes), sum(sizes)
