"""Benching log files: one log from its paths (the work unit ``uwbcli.parallel`` runs, in a local process or on
a Dask worker), and several logs' results pooled into one.

The pooled result is a :class:`BenchResult` like a single log's (so it has the same report, table and gates):
its error figures are over every file's scored fixes together (the honest-sigma figures over every file's ok
fixes together), its counts the files' sums, ``max_ok_error_m`` the largest, ``time_per_epoch_us`` the files'
values weighted by their epochs, ``crlb_rmse_m`` the RMS of the bound over every scored fix, and each reference
point's mean-position error the error of the mean over every fix at that point
(:func:`uwbcli.bench.points.pool_point_errors`). ``pcrlb_rmse_m`` is not pooled (null).
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from uwbcli.bench import MAX_GAP_S, MAX_REPEAT
from uwbcli.bench.crlb import rms
from uwbcli.bench.points import pool_point_errors
from uwbcli.bench.result import BenchResult, MethodResult, TruthInfo
from uwbcli.bench.stats import COUNT_STATS, Scoring, Stat, error_stats, sigma_stats
from uwbcli.errors import UwbError, UwbUsageError
from uwbcli.parallel import SEQUENTIAL, Failures, Workers

if TYPE_CHECKING:
    from uwbcli.algorithms.base import Tuning
    from uwbcli.bench.result import Progress
    from uwbcli.bench.truth_match import TruthSpec
    from uwbcli.model import CalibrationTable, Site

FILES_FORMAT = "uwb-bench-files/1"


@dataclass(frozen=True)
class BenchJob:
    """What ``uwb bench LOG...`` was asked, but the log, with the files it names read once
    (:func:`bench_job`: a bad one is one error, not one per log; stdin read once): picklable records and numbers."""

    site: Site
    site_name: str
    methods: tuple[str, ...]
    tuning: Tuning
    spec: TruthSpec
    calibration: CalibrationTable | None = None
    calibration_name: str | None = None
    tag_height: float | None = None
    repeat: int = 3
    smooth: bool = False
    scoring: Scoring = "ok"


def bench_job(site_path: str, methods: Sequence[str], tuning: Tuning, truth_path: str | None = None,
              path_path: str | None = None, max_gap: float | None = None, calibration_path: str | None = None,
              channel_truth_path: str | None = None, tag_height: float | None = None, repeat: int = 3,
              smooth: bool = False, scoring: Scoring = "ok") -> BenchJob:
    """The job of ``uwb bench`` with its site, calibration, truth (trajectory or path) and channel truth read;
    its choices checked first (:func:`check_truth_choice`, :func:`check_repeat`, :func:`method_names`): the
    CLI's and the API's one home for them."""
    from uwbcli.bench.truth_match import TruthSpec
    from uwbcli.io.calibration_file import read_calibration
    from uwbcli.io.site import read_site_for_ranges
    from uwbcli.io.truth import read_path_csv, read_truth_csv
    from uwbcli.localize.methods import check_smooth_flag

    check_truth_choice(truth_path, path_path, max_gap)
    methods = method_names(methods)
    repeat = check_repeat(repeat)
    smooth = check_smooth_flag(smooth)
    site = read_site_for_ranges(site_path, tag_height)
    calibration = read_calibration(calibration_path) if calibration_path else None
    if truth_path:
        spec = TruthSpec(trajectory=read_truth_csv(truth_path), tolerance_s=max_gap)
    elif path_path:
        spec = TruthSpec(path=read_path_csv(path_path), path_source=path_path)
    else:
        spec = TruthSpec()
    if channel_truth_path:
        spec.channels = read_calibration(channel_truth_path)
    return BenchJob(site, site_path, tuple(methods), tuning, spec, calibration, calibration_path, tag_height, repeat,
                    smooth, scoring)


def check_truth_choice(truth_path: str | None, path_path: str | None, max_gap: float | None) -> None:
    """What a log is scored against: a truth trajectory or a reference path, not both (or neither: its labelled
    reference points); ``--max-gap`` is the trajectory's time tolerance, so it needs ``--truth`` (a path and
    the points have no times to match), and a number of seconds 0..MAX_GAP_S (the CLI's option has the same
    bound; the API's value is checked here). A usage error otherwise."""
    if truth_path and path_path:
        raise UwbUsageError("give --truth or --path, not both")
    if max_gap is None:
        return
    if isinstance(max_gap, bool) or not isinstance(max_gap, numbers.Real):
        raise UwbUsageError(f"must be a number of seconds, got {max_gap!r}", field="--max-gap")
    if not 0.0 <= max_gap <= MAX_GAP_S:  # NaN too
        raise UwbUsageError(f"must be 0..{MAX_GAP_S:g} seconds, got {max_gap!r}", field="--max-gap")
    if not truth_path:
        raise UwbUsageError("--max-gap is the time tolerance of a --truth trajectory: give --truth, or drop "
                            "--max-gap (a --path or the reference points are matched by position, not time)")


def check_repeat(repeat: object) -> int:
    """``--repeat``: a whole number of timed runs, 1..MAX_REPEAT, as an ``int`` (the API's ``np.int64(2)`` is 2)."""
    if isinstance(repeat, bool) or not isinstance(repeat, numbers.Integral):
        raise UwbUsageError(f"must be a whole number of runs, got {repeat!r}", field="--repeat")
    runs = int(repeat)
    if not 1 <= runs <= MAX_REPEAT:
        raise UwbUsageError(f"must be 1..{MAX_REPEAT} timed runs, got {repeat}", field="--repeat")
    return runs


def method_names(methods: str | Sequence[str]) -> tuple[str, ...]:
    """``--algo``: "all", a comma list, or (the API) a list of names, as the method names in order (a name given
    twice once); an unknown name, a non-name or no name at all is a usage error."""
    from uwbcli.algorithms import METHOD_NAMES

    if isinstance(methods, str):
        if methods.strip().lower() == "all":
            return tuple(METHOD_NAMES)
        given: list[object] = [n for n in methods.split(",") if n.strip()]
    elif isinstance(methods, Sequence):
        given = list(methods)
    else:
        raise UwbUsageError(f"needs \"all\", a comma list or a list of method names, got {type(methods).__name__}",
                            field="--algo")
    names = []
    for n in given:
        if not isinstance(n, str):
            raise UwbUsageError(f"needs method names (str: ils, ckf-c, ...), got {type(n).__name__}", field="--algo")
        name = n.strip().lower()
        if name not in METHOD_NAMES:
            raise UwbUsageError(f"unknown method {name!r} (known: {', '.join(METHOD_NAMES)}, all)", field="--algo")
        names.append(name)
    if not names:
        raise UwbUsageError("names no method", field="--algo")
    return tuple(dict.fromkeys(names))


def bench_log(log_path: str, job: BenchJob, point: str | None = None,
              progress: Progress | None = None,
              on_read: Callable[[list[str]], None] | None = None) -> tuple[BenchResult, list[str]]:
    """Bench ``job.methods`` on one log; ``point``: label every epoch with this reference point first (a
    static session whose file name names its point). Returns the result and the reader's warnings (damaged or
    cut-short MCAP), also given to ``on_read`` as soon as the log is read (before the methods run: the warnings
of a log that then fails are seen); ``progress(done, total, line)`` after each method. Both callbacks are
for a run in this process (a worker gets none)."""
    from uwbcli.bench.runner import run_bench
    from uwbcli.io.rangelog import RangeLogInfo, load_range_table

    site = job.site
    infos: list[RangeLogInfo] = []
    table = load_range_table(log_path, infos=infos)
    if on_read is not None:
        on_read(infos[0].warnings())
    if point is not None:
        if point not in site.reference_points:
            known = ", ".join(sorted(site.reference_points)) or "none"
            raise UwbError(f"--point-from-filename: point {point!r} is not a reference point of the site "
                           f"(known: {known})", source=log_path)
        table = table.replace(points=[point] * len(table))
    result = run_bench(table, site, job.spec, list(job.methods), log=log_path, site_name=job.site_name,
                       tuning=job.tuning, calibration=job.calibration, calibration_name=job.calibration_name,
                       tag_height=job.tag_height, repeat=job.repeat, progress=progress, smooth=job.smooth,
                       scoring=job.scoring)
    return result, infos[0].warnings()


def bench_logs(logs: Sequence[str], job: BenchJob, points: Sequence[str | None], workers: Workers = SEQUENTIAL,
               on_done: Callable[[int, list[str]], None] | None = None, contexts: Sequence[Any] = (),
               report: Callable[[UwbError], None] | None = None
               ) -> tuple[list[BenchResult], BenchResult | None, Failures]:
    """Every log benched (:func:`bench_log`, each with its point or None) as ``workers`` says, and the results
    of those that could be pooled (None: no log could); ``on_done(i, read_warnings)`` in input order as the
    logs are done; ``contexts`` as :func:`uwbcli.parallel.run_units`'s. A log that fails is ``report``-ed and
    left out, the others carry on (:func:`uwbcli.parallel.run_each`: the rule of every command on several logs);
    the failures are returned."""
    from uwbcli.parallel import run_each

    units = [(path, job, point) for path, point in zip(logs, points)]
    out, failures = run_each(bench_log, units, list(logs), workers,
                             None if on_done is None else  # its warnings naming the log as given (Workers.as_given)
                             lambda i, r: on_done(i, [workers.as_given(w, logs[i]) for w in r[1]]), contexts, report,
                             paths=1)
    results = [r for _, (r, _) in out]
    for (i, _), r in zip(out, results):  # named as given (a Dask worker was given it absolute: Workers.path)
        r.log = logs[i]
    from uwbcli.io.site import geometry_warnings

    return results, pool_results(results, geometry_warnings(job.site)) if results else None, failures


def files_gate_failures(results: Sequence[BenchResult], pooled: BenchResult,
                        gates: Sequence[tuple[str, float]]) -> list[str]:
    """The ``--fail-above`` gates on the pooled figures and on each log's."""
    from uwbcli.bench.report import gate_failures

    failures = [f"pooled: {f}" for f in gate_failures(pooled, gates)]
    return failures + [f"{r.log}: {f}" for r in results for f in gate_failures(r, gates)]


def _pool_method(name: str, parts: Sequence[MethodResult]) -> MethodResult:
    import numpy as np

    errors = np.concatenate([m.errors for m in parts])
    scored = np.concatenate([m.scored if m.scored is not None else np.zeros(len(m.errors), bool) for m in parts])
    stats = {s.value: v for s, v in error_stats(errors, scored).items()}
    for s in COUNT_STATS:
        if s is not Stat.EPOCHS:
            stats[s.value] = float(sum(m.stats.get(s.value, 0.0) for m in parts))
    ok_max = [m.stats.get(Stat.MAX_OK_ERROR.value, float("nan")) for m in parts]
    stats[Stat.MAX_OK_ERROR.value] = max((v for v in ok_max if v == v), default=float("nan"))
    weights = [(m.stats.get(Stat.TIME_PER_EPOCH.value, float("nan")), len(m.t)) for m in parts]
    weights = [(v, n) for v, n in weights if v == v]
    total = sum(n for _, n in weights)
    stats[Stat.TIME_PER_EPOCH.value] = sum(v * n for v, n in weights) / total if total else float("nan")
    crlb = np.concatenate([m.crlb for m in parts])
    stats[Stat.CRLB.value] = rms(crlb[scored])
    stats[Stat.PCRLB.value] = float("nan")
    ratios = [m.sigma_ratio for m in parts if m.sigma_ratio is not None]
    sigma_ratio = np.concatenate(ratios) if ratios else None
    if sigma_ratio is not None:  # honest sigmas: over every log's ok fixes together
        stats.update(sigma_stats(sigma_ratio))
    for key in {k for m in parts for k in m.stats} - set(stats):  # optional figures: rejected sums, channels max
        values = [m.stats[key] for m in parts if key in m.stats and m.stats[key] == m.stats[key]]
        stats[key] = (sum(values) if key == "rejected" else max(values)) if values else float("nan")
    statuses: dict[str, int] = {}
    for m in parts:
        for status, n in m.statuses.items():
            statuses[status] = statuses.get(status, 0) + n
    models = {m.crlb_model for m in parts}
    first = parts[0]
    return MethodResult(name=name, family=first.family, stats=stats, t=np.zeros(0), tags=[], xy=np.zeros((0, 2)),
                        status=[], errors=errors, crlb=crlb, scored=scored,
                        crlb_model=models.pop() if len(models) == 1 else "mixed", statuses=statuses,
                        point_errors=pool_point_errors([m.point_errors for m in parts]),
                        sigma_ratio=sigma_ratio)


def pool_results(results: Sequence[BenchResult], site_notes: Sequence[str] = ()) -> BenchResult:
    """Several logs' results as one (see the module's notes); the logs must share their truth kind. A method not
    run on some log (:attr:`BenchResult.not_run`) is not pooled: it is not run in the pooled result either.
    ``site_notes``: the warnings about the one site the logs share (``geometry_warnings``), said once; every
    other warning is a log's and names it, even one every log has (two logs with the same gap are two gaps)."""
    first = results[0]
    reasons: dict[str, list[str]] = {}  # every log's reason, in the logs' order (one log's alone read as the only one)
    for r in results:
        for n, why in r.not_run.items():
            reasons.setdefault(n, []).append(f"{r.log}: {why}")
    not_run = {n: "; ".join(why) for n, why in reasons.items()}
    names = [m.name for m in first.methods if m.name not in not_run]
    kinds = {r.truth.kind for r in results}
    if len(kinds) > 1:
        raise UwbError(f"the logs were scored against different truths ({', '.join(sorted(kinds))}): "
                       "bench them separately")
    methods = [_pool_method(n, [r.method(n) for r in results]) for n in names]
    truth = TruthInfo(kind=first.truth.kind, source=first.truth.source,
                      matched=sum(r.truth.matched for r in results), epochs=sum(r.truth.epochs for r in results),
                      tolerance_s=first.truth.tolerance_s)
    tags = list(dict.fromkeys(t for r in results for t in r.tag_list))
    shared = [w for w in site_notes if all(w in r.warnings for r in results)]  # the site's: said once
    warnings = shared + [f"{r.log}: {w}" for r in results for w in r.warnings if w not in shared]
    return BenchResult(log=f"{len(results)} logs pooled", site=first.site, truth=truth, methods=methods,
                       anchors=first.anchors, anchor_ids=list(first.anchor_ids),
                       epochs=sum(r.epochs for r in results), tag_list=tags, repeat=first.repeat,
                       range_sigma_m=first.range_sigma_m, calibration=first.calibration,
                       tag_height=first.tag_height, warnings=warnings, scoring=first.scoring, not_run=not_run)


def files_to_json(results: Sequence[BenchResult], pooled: BenchResult) -> dict[str, Any]:
    """The combined report of several logs, format ``uwb-bench-files/1``: ``logs`` (in input order),
    ``pooled`` and each of ``files`` an ``uwb-bench/1`` report (docs/bench.md)."""
    from uwbcli.bench.report import to_json

    return {"format": FILES_FORMAT, "logs": [r.log for r in results], "pooled": to_json(pooled),
            "files": [to_json(r) for r in results]}


def files_to_markdown(results: Sequence[BenchResult], pooled: BenchResult) -> str:
    """The pooled markdown report, then each log's."""
    from uwbcli.bench.report import to_markdown

    return "\n".join(to_markdown(r) for r in (pooled, *results))


def files_table(results: Sequence[BenchResult], key: Stat = Stat.RMSE) -> tuple[list[str], list[list[str]]]:
    """A row per log, a column per method (in the pooled order of the first log, then a method not run on it):
    each cell ``key``, or "not run" on a log the method could not run on (:attr:`BenchResult.not_run`)."""
    names = list(dict.fromkeys([m.name for m in results[0].ranked(key)] + [n for r in results for n in r.not_run]))
    rows = []
    for r in results:
        cells = []
        for n in names:
            if n in r.not_run:
                cells.append("not run")
                continue
            v = r.method(n).stats.get(key.value, float("nan"))
            cells.append("-" if v != v else f"{v:.3f}")
        rows.append([r.log, *cells])
    return ["log", *names], rows
