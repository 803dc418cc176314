"""Issue 18's whole-process figures, for benchmarks/perf.py (``--only gn,pipeline,startup,threads``).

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
* ``gn`` (:func:`gauss_newton_peer`): ils, ils-c, ds, dsrm against a plain batched numpy Gauss-Newton on the
  methods walk; the default (robust) ils and ils-c also against :func:`batched_robust_gauss_newton`, the same
  robust work in plain batched numpy, with how far its fixes and statuses are from ours, at 600 and 6,000
  epochs and on the walk calibrated with its true channel errors.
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
from itertools import combinations
from pathlib import Path
from typing import Any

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
    plain_run = _uwb() + ["localize", str(hour / "walk.csv"), "--site", str(hour / "site.json"), "--algo", "ekf-c",
                          "-o", str(hour / "track.csv")]
    smooth_run = plain_run + ["--smooth"]
    for _ in range(repeat):  # interleaved; _cpu: the median CPU of each command's runs
        _wall(plain_run)
        _wall(smooth_run)
    smooth_us = (_cpu(smooth_run) - _cpu(plain_run)) / n_hour * 1e6
    print(f"  --smooth on the 1 h ekf-c CSV run: {smooth_us:.1f} us an epoch of CPU over the same run without it "
          f"(medians of {repeat} interleaved runs; RTS, the smoothed rows' status re-test; target <= 15 us)")
    results["smooth_us_per_epoch"] = smooth_us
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


def _closed_form(anchors: np.ndarray, r: np.ndarray, v: np.ndarray, with_bias: bool) -> np.ndarray:
    """The robust peer's start, the DSRM fix: the linear least-squares fix of ``r_i^2 - |a_i|^2 = -2 a_i.p +
    |p|^2`` in (x, y, |p|^2) over each epoch's valid ranges ``v``, weighted 1 / r_i^2 (the noise of r_i^2 is
    2 r_i n_i; eliminating |p|^2 leaves DSRM's differences with its full Q, so the same fix), the bias the mean
    residual there; NaN where singular."""
    n, m = r.shape
    G = np.concatenate([-2.0 * anchors, np.ones((m, 1))], axis=1)  # (m, 3)
    wv = v / np.maximum(r, 1e-3) ** 2
    A = np.einsum("mi,nm,mj->nij", G, wv, G)
    b = np.einsum("mi,nm->ni", G, wv * (r * r - (anchors * anchors).sum(axis=1)))
    x = np.full((n, 3 if with_bias else 2), np.nan)
    ok = _well_posed(A)
    x[ok, :2] = np.linalg.solve(A[ok], b[ok][..., None])[:, :2, 0]
    if with_bias:
        rho = np.sqrt(((x[:, None, :2] - anchors) ** 2).sum(axis=2))
        x[:, 2] = (v * (r - rho)).sum(axis=1) / v.sum(axis=1)
    return x


def _well_posed(A: np.ndarray) -> np.ndarray:
    """The conditioning test ILS uses (geometry.well_conditioned): |det| > 1e-8 trace^k."""
    k = A.shape[-1]
    return np.abs(np.linalg.det(A)) > 1e-8 * (np.einsum("nii->n", A) + 1e-12) ** k


def _residuals(anchors: np.ndarray, r: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = x[:, None, :2] - anchors
    rho = np.maximum(np.sqrt((d * d).sum(axis=2)), 1e-9)
    e = r - rho - (x[:, 2:3] if x.shape[1] == 3 else 0.0)
    return e, d / rho[..., None]


def _huber(e: np.ndarray, c: float) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.minimum(1.0, c / np.abs(e))


def _robust_gn(anchors: np.ndarray, r: np.ndarray, v: np.ndarray, x0: np.ndarray, iterations: int, tol: float,
               c: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Newton (``c``: Huber IRLS at scale c, reweighted every iterate) from x0 for every epoch, the epochs
    that stop (step < tol, or singular) dropped from the active set. Returns x, converged, solvable."""
    n, k = x0.shape
    x = x0.copy()
    converged = np.zeros(n, dtype=bool)
    solvable = np.isfinite(x).all(axis=1)
    act = np.flatnonzero(solvable)
    for _ in range(iterations):
        if len(act) == 0:
            break
        e, u = _residuals(anchors, r[act], x[act])
        H = np.ones(u.shape[:2] + (k,))
        H[..., :2] = u
        w = v[act] if c is None else v[act] * _huber(e, c)
        A = np.einsum("nmi,nm,nmj->nij", H, w, H)
        g = np.einsum("nmi,nm->ni", H, w * e)
        ok = _well_posed(A)
        step = np.linalg.solve(A[ok], g[ok][..., None])[..., 0]
        solvable[act[~ok]] = False
        act = act[ok]
        x[act] += step
        done = np.sqrt((step[:, :2] ** 2).sum(axis=1)) < tol
        converged[act[done]] = True
        act = act[~done]
    x[~solvable] = np.nan
    return x, converged, solvable


def _passes(anchors: np.ndarray, x: np.ndarray, e: np.ndarray, used: np.ndarray, unknowns: int, sigma_t: float,
            alpha: float, box: tuple[float, float, float, float], max_bias: float) -> np.ndarray:
    """integrity.py's test: chi-square of the used ranges' residuals (dof = used - unknowns, its threshold at
    alpha), at least max(unknowns, 3) used, the position in the site box, |bias| within its bound."""
    from uwbcli.algorithms.integrity import chi2_threshold

    T = (np.where(used, np.nan_to_num(e), 0.0) ** 2).sum(axis=1) / sigma_t ** 2
    dof = used.sum(axis=1) - unknowns
    limit = np.array([chi2_threshold(d, alpha) for d in range(max(int(dof.max(initial=0)), 0) + 1)])
    ok = np.where(dof > 0, T <= limit[np.maximum(dof, 0)], True) & (used.sum(axis=1) >= max(unknowns, 3))
    with np.errstate(invalid="ignore"):
        ok &= (x[:, 0] >= box[0]) & (x[:, 0] <= box[1]) & (x[:, 1] >= box[2]) & (x[:, 1] <= box[3])
        if x.shape[1] == 3:
            ok &= ~(np.abs(x[:, 2]) > max_bias)
    return ok


def batched_robust_gauss_newton(anchors: np.ndarray, ranges: np.ndarray, with_bias: bool
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The like-for-like peer of the default (robust) ILS / ILS-C, plain batched numpy written the obvious way
    (epoch-major (n, m, k) arrays, einsum normal equations, det, batched solve): the work algorithms/ils.py's
    docstring lists. Start: the closed form of :func:`_closed_form` (DSRM-like; not the centroid). Huber IRLS
    at algorithms/base.py's scale (1.5 x the test sigma), tolerance 1e-4 m, 3 x 20 iterations; the integrity
    test of integrity.py (chi-square at alpha 1e-3 on the ranges of weight >= 0.5, site box, common bias
    bound); on the epochs with a rejected range or a failed test (and a spare range), the leave-one-out
    restarts: each subset's plain Gauss-Newton fix (20 iterations) from its closed form, then the robust solve
    on all the ranges from it; those and the subsets' fixes are candidates, the passing one of least Cauchy
    cost (at the same scale) replaces the epoch's fix if it costs less than that fix (when it passed), and
    another passing candidate far from the chosen fix makes it ambiguous. Then the rejected ranges out and one
    plain refit, the covariance (H^T W H)^-1 sigma^2, the final test and RAIM's protection level within the alert limit
    after an exclusion (which needs k + 1 spare ranges for k excluded), else the protection limit
    (``raim.verified``). Returns the fixes (n, k), the covariances
    (n, k, k) and whether each is ok (ILS's status ``ok``)."""
    from uwbcli.algorithms import Tuning
    from uwbcli.algorithms.base import robust_scale_m
    from uwbcli.algorithms.integrity import chi2_threshold, site_box
    from uwbcli.algorithms.raim import AMBIGUITY_MIN_M, AMBIGUITY_SIGMAS, MIRROR_MAX_RANGES

    tuning = Tuning()
    lim, sigma, tol, its = tuning.integrity, tuning.range_sigma_m, tuning.tolerance_m, tuning.max_iterations
    c, sigma_t, k = robust_scale_m(tuning), lim.test_sigma(sigma), 3 if with_bias else 2
    box = site_box(anchors, lim)

    def test(x: np.ndarray, e: np.ndarray, used: np.ndarray) -> np.ndarray:
        return _passes(anchors, x, e, used, k, sigma_t, lim.alpha, box, lim.max_common_bias_m)

    def cauchy(e: np.ndarray) -> np.ndarray:
        return 0.5 * np.log1p((np.nan_to_num(e) / c) ** 2).sum(axis=1)

    valid = np.isfinite(ranges)
    r, v = np.where(valid, ranges, 0.0), valid.astype(float)
    enough = valid.sum(axis=1) >= 3
    x, conv, solv = _robust_gn(anchors, r, v, _closed_form(anchors, r, v, with_bias), 3 * its, tol, c)
    e = np.where(valid, _residuals(anchors, r, np.nan_to_num(x))[0], np.nan)
    w = _huber(e, c)
    own_ok = test(x, e, valid & (w >= 0.5))
    clear = np.ones(len(x), dtype=bool)
    rows = np.flatnonzero(enough & (~(own_ok & conv) | (valid & (w < 0.5)).any(axis=1)) & (valid.sum(axis=1) > 3))
    if len(rows):  # the leave-one-out restarts, all the subsets of all those epochs in one batch
        ep, j = np.nonzero(valid[rows])
        keep = valid[rows].sum(axis=1)[ep] > 3
        epoch, j = rows[ep[keep]], j[keep]
        sv = v[epoch].copy()
        sv[np.arange(len(epoch)), j] = 0.0
        sfix, _, _ = _robust_gn(anchors, r[epoch], sv, _closed_form(anchors, r[epoch], sv, with_bias), its, tol,
                                None)
        found = np.isfinite(sfix).all(axis=1)
        cx, cconv, csolv = _robust_gn(anchors, r[epoch], v[epoch], np.where(found[:, None], sfix, x[epoch]),
                                      3 * its, tol, c)
        cx, cconv, csolv = np.concatenate([cx, sfix]), np.concatenate([cconv, found]), np.concatenate([csolv, found])
        epoch2 = np.concatenate([epoch, epoch])
        ce = np.where(valid[epoch2], _residuals(anchors, r[epoch2], np.nan_to_num(cx))[0], np.nan)
        cw = _huber(ce, c)
        cost = np.where(csolv & test(cx, ce, valid[epoch2] & (cw >= 0.5)), cauchy(ce), np.inf)
        order = np.lexsort((cost, epoch2))  # the least cost candidate of each epoch ...
        first = order[np.r_[True, epoch2[order][1:] != epoch2[order][:-1]]]
        first = first[cost[first] < np.where(solv & own_ok, cauchy(e), np.inf)[epoch2[first]]]  # ... if cheaper
        won = epoch2[first]
        x[won], w[won], conv[won], solv[won] = cx[first], cw[first], cconv[first], True
        chosen = cauchy(e)
        chosen[won] = cost[first]
        # ambiguous: a passing subset fix (over-determined) or a candidate within 1 of the chosen cost lies
        # farther than max(0.5 m, 4 test sigmas) from the chosen fix
        se = np.where(sv > 0, _residuals(anchors, r[epoch], np.nan_to_num(sfix))[0], np.nan)
        sub_ok = found & (sv.sum(axis=1) > k) & test(np.nan_to_num(sfix), se, sv > 0)
        far = max(0.5, 4.0 * sigma_t)
        for cand, eps, fine in ((np.nan_to_num(sfix), epoch, sub_ok),
                                (np.nan_to_num(cx), epoch2, np.isfinite(cost) & (cost <= chosen[epoch2] + 1.0))):
            clear[eps[fine & (np.hypot(*(cand[:, :2] - x[eps, :2]).T) > far)]] = False
    rejected = valid & (w < 0.5)
    rows = np.flatnonzero(rejected.any(axis=1) & ((valid & ~rejected).sum(axis=1) >= 3))
    if len(rows):  # the rejected ranges out, one plain refit
        kv = v[rows] * ~rejected[rows]
        rx, rconv, rsolv = _robust_gn(anchors, r[rows], kv, x[rows], its, tol, None)
        good = rconv & rsolv
        x[rows[good]], conv[rows[good]] = rx[good], True
        w[rows[good]] = np.where(kv[good] > 0, 1.0, 0.0)
    x[~enough] = np.nan
    cov = np.full((len(x), k, k), np.nan)
    _, u = _residuals(anchors, r, np.nan_to_num(x))
    H = np.ones(u.shape[:2] + (k,))
    H[..., :2] = u
    A = np.einsum("nmi,nm,nmj->nij", H, v * np.nan_to_num(w), H)
    ok = solv & _well_posed(A)
    cov[ok] = np.linalg.inv(A[ok]) * sigma ** 2
    e = np.where(valid, _residuals(anchors, r, np.nan_to_num(x))[0], np.nan)
    used = valid & (w >= 0.5)
    excluded, spare = (valid & ~used).sum(axis=1), used.sum(axis=1) - k
    ok = test(x, e, used) & conv & solv & clear & ((excluded == 0) | (spare > excluded))
    rows = np.flatnonzero(ok & ((excluded > 0) | ((spare > 0) & (used.sum(axis=1) > 3))))
    if len(rows):  # verified: RAIM's protection level within 1 m after an exclusion, else within 2 m
        Hu = H[rows] * used[rows][..., None]
        N = np.einsum("nmi,nmj->nij", Hu, Hu)
        dof = spare[rows]
        fine = _well_posed(N) & (dof > 0)
        N[~fine] = np.eye(k)
        S = np.linalg.solve(N, Hu.transpose(0, 2, 1))  # (n, k, m)
        s_ii = 1.0 - np.einsum("nmu,num->nm", Hu, S)
        moves = np.hypot(S[:, 0], S[:, 1])
        slope = np.where(used[rows] & (s_ii > 1e-9), moves / np.sqrt(np.maximum(s_ii, 1e-9)),
                         np.where(used[rows] & (moves > 1e-9), np.inf, 0.0)).max(axis=1)
        pbias = sigma_t * np.sqrt([chi2_threshold(d, lim.alpha) if d > 0 else 0.0 for d in dof])
        ok[rows] = fine & (slope * pbias <= np.where(excluded[rows] > 0, lim.alert_limit_m, lim.protection_limit_m))
    # verified: on 3 or 4 used ranges, no fix beyond the line of two used anchors (far from every other used one)
    # by more than half the ambiguity distance: its mirror fits with positive faults (raim.mirror_ambiguous)
    half = 0.5 * max(AMBIGUITY_MIN_M, AMBIGUITY_SIGMAS * sigma_t)
    few = valid.sum(axis=1) <= MIRROR_MAX_RANGES
    xy = np.nan_to_num(x[:, :2])
    for i, j in combinations(range(len(anchors)), 2):
        t = anchors[j] - anchors[i]
        side_fix = (t[0] * (xy[:, 1] - anchors[i, 1]) - t[1] * (xy[:, 0] - anchors[i, 0])) / np.hypot(t[0], t[1])
        side = np.sign(t[0] * (anchors[:, 1] - anchors[i, 1]) - t[1] * (anchors[:, 0] - anchors[i, 0]))
        others = used.copy()
        others[:, [i, j]] = False
        near = others & (side_fix[:, None] * side[None, :] >= -half)  # another anchor not beyond: no mirror
        ok &= ~(few & used[:, i] & used[:, j] & others.any(axis=1) & ~near.any(axis=1))
    return x, cov, ok


def gauss_newton_peer(repeat: int, seed: int = 7) -> dict:
    """ils and ils-c (``Estimator.run``) against :func:`batched_gauss_newton` on perf.py's methods walk, and
    ds, dsrm on the same walk; the default ils and ils-c also against :func:`batched_robust_gauss_newton` (the
    same robust work) on that walk, on a 6,000-epoch walk (the same scenario, 10 minutes) and on the walk's
    ranges calibrated with its true channel errors. Each method and the peer run in turn (ours, peer, ours,
    peer, ...), timed in process CPU time: on a shared, loaded machine wall time mostly measures the other
    processes. Reported: the median of each and the median of the per-pair ratios."""
    from uwbcli.algorithms import REGISTRY, Tuning

    sim, prep = _walk(60.0, seed)
    t, ranges, anchors = prep.t, prep.ranges, prep.anchors_xy
    runs = max(repeat, 5)
    out: dict[str, tuple] = {}
    # the defaults, then the paper's plain ILS / ILS-C (``--robust none``: no robust loss, no consensus restarts;
    # the integrity test and the covariance stay), the peer's own work plus that test
    for name, loss in (("ils", None), ("ils-c", None), ("ds", None), ("dsrm", None), ("ils", "none"),
                       ("ils-c", "none")):
        with_bias = name == "ils-c"

        def ours(name=name, loss=loss):
            REGISTRY[name](anchors, Tuning(robust_loss=loss), prep.anchor_ids).run(t, ranges)

        def peer(with_bias=with_bias):
            batched_gauss_newton(anchors, ranges, with_bias)

        mine, theirs, ratio = _pairs(ours, peer, runs, len(t))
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
        if loss is None and name.startswith("ils"):
            out[f"{label} robust peer"] = _robust_peer(label, prep, runs)
    long_prep = _walk(600.0, seed)[1]
    cal_prep = _walk(60.0, seed, calibrated=True)[1]
    for name in ("ils", "ils-c"):
        out[f"{name} robust peer 6000"] = _robust_peer(name, long_prep, max(3, runs // 2))
        out[f"{name} robust peer calibrated"] = _robust_peer(name, cal_prep, runs, "calibrated ")
        def ours_calibrated(name: str = name) -> None:
            REGISTRY[name](cal_prep.anchors_xy, Tuning()).run(cal_prep.t, cal_prep.ranges)

        def peer_calibrated(name: str = name) -> None:
            batched_gauss_newton(cal_prep.anchors_xy, cal_prep.ranges, name == "ils-c")

        mine, theirs, ratio = _pairs(ours_calibrated, peer_calibrated, runs, len(cal_prep.t))
        out[f"{name} calibrated"] = (mine, theirs, ratio)
        print(f"gn: {name} on the calibrated walk {mine:.1f} us/epoch against the plain batched numpy "
              f"Gauss-Newton {theirs:.1f} us/epoch: {ratio:.2f}x (target <= 1.5x)")
    return out


def _walk(duration_s: float, seed: int, calibrated: bool = False) -> tuple[Any, Any]:
    """perf.py's methods walk (4 corner anchors, 10 Hz) of ``duration_s``, prepared (``calibrated``: with the
    simulation's true channel errors)."""
    from uwbcli.localize import prepare_ranges
    from uwbcli.model import RangeTable
    from uwbcli.simulate import Scenario, layout_anchors, simulate_walk

    sim = simulate_walk(Scenario(anchors=layout_anchors(4, "corners"), duration_s=duration_s, seed=seed))
    return sim, prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site,
                               sim.errors_table() if calibrated else None)


def _pairs(ours: Callable[[], Any], peer: Callable[[], Any], runs: int, epochs: int) -> tuple[float, float, float]:
    """Both once (warm-up), then ``runs`` interleaved pairs in CPU time: the medians (us per epoch) of each and
    of the per-pair ratios."""
    def cpu(fn: Callable[[], Any]) -> float:
        t0 = time.process_time()
        fn()
        return time.process_time() - t0

    ours(), peer()
    pairs = [(cpu(ours), cpu(peer)) for _ in range(runs)]
    return (statistics.median(a for a, _ in pairs) / epochs * 1e6,
            statistics.median(b for _, b in pairs) / epochs * 1e6, statistics.median(a / b for a, b in pairs))


def _robust_peer(name: str, prep: Any, runs: int, what: str = "") -> tuple:
    """The default ``name`` (ils or ils-c) against :func:`batched_robust_gauss_newton` on ``prep``: the times,
    the ratio, the epochs whose fixes differ by more than 1 mm, the largest difference (m), the epochs whose
    ok / not ok differs, and the epochs the consensus restarts (a range rejected or the test failed)."""
    from uwbcli.algorithms import REGISTRY, Tuning

    t, ranges, anchors, with_bias = prep.t, prep.ranges, prep.anchors_xy, name == "ils-c"
    result: dict[str, Any] = {}

    def ours() -> None:
        result["ours"] = REGISTRY[name](anchors, Tuning(), prep.anchor_ids).run(t, ranges)

    def peer() -> None:
        result["peer"] = batched_robust_gauss_newton(anchors, ranges, with_bias)

    mine, theirs, ratio = _pairs(ours, peer, runs, len(t))
    mine_out, (x, _, ok) = result["ours"], result["peer"]
    d = np.hypot(mine_out["x"] - x[:, 0], mine_out["y"] - x[:, 1])
    d = np.where(np.isnan(d) & (np.isnan(mine_out["x"]) == np.isnan(x[:, 0])), 0.0, d)
    differ, worst = int(np.count_nonzero(~(d <= 1e-3))), float(np.nanmax(d, initial=0.0))
    status = int(np.count_nonzero((np.array(mine_out["status"]) == "ok") != ok))
    restarted = _restarted(anchors, ranges, with_bias)
    suspect = len(t) - int(np.count_nonzero(ok))
    print(f"gn: {name} on the {what}{len(t):,}-epoch walk {mine:.1f} us/epoch against the same robust work in "
          f"plain batched numpy (DSRM start, Huber IRLS, integrity test, leave-one-out restarts, refit, "
          f"covariance, RAIM) {theirs:.1f} us/epoch: {ratio:.2f}x (median of {runs} pairs); epochs restarted "
          f"{restarted:,}, not ok {suspect:,}; fixes > 1 mm apart: {differ} (largest {worst * 1e3:.2g} mm), "
          f"ok differs: {status}")
    return mine, theirs, ratio, differ, worst, status, restarted, suspect


def _restarted(anchors: np.ndarray, ranges: np.ndarray, with_bias: bool) -> int:
    """The epochs the default ILS (ILS-C) restarts from its leave-one-out fixes (``ils._consensus``'s rows)."""
    from uwbcli.algorithms import Tuning, ils

    seen: list[int] = []
    consensus = ils._consensus

    def counting(*args: Any, **kwargs: Any) -> Any:
        seen.append(len(args[3]))
        return consensus(*args, **kwargs)

    ils._consensus = counting
    try:
        ils.ils_robust(anchors, ranges, Tuning(), with_bias)
    finally:
        ils._consensus = consensus
    return sum(seen)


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
