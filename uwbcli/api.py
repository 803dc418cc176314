"""The Python API (docs/python-api.md): uwb's files and stages as pandas DataFrames and matplotlib Figures.

Everything here is what the CLI runs, called without click and without printing::

    from uwbcli import api
    ranges = api.read_ranges("samples/sim/walk.csv")          # t, tag, point, one column per anchor (m)
    track = api.localize("samples/sim/walk.csv", "samples/sim/site.json", algo="ckf-c")
    result = api.bench("samples/sim/walk.csv", "samples/sim/site.json", truth="samples/sim/truth.csv")
    api.bench_table(result)                                    # one row per method
    api.bench_figures(result)["error_cdf"]                     # a Figure; pyplot's state is never touched

A bad file or argument raises :class:`uwbcli.errors.UwbError` (its message names the file, line and field, and
the API's own argument names: ``tag_height``, not ``--tag-height``), through the CLI's own checks; a path is a
``str`` or a ``pathlib.Path`` everywhere. pandas is a dependency of uwbcli; the figures need matplotlib (the
``plot`` extra).
"""

from __future__ import annotations

import functools
import os
import re
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

from uwbcli.errors import UwbError, UwbWarning
from uwbcli.parallel import absolute

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from uwbcli.bench.result import BenchResult
    from uwbcli.io.rangelog import RangeLogInfo
    from uwbcli.model import RangeTable, Site, Track
    from uwbcli.model.calibration import CalibrationTable

__all__ = ["bench", "bench_figures", "bench_table", "localize", "read_bench_report", "read_calibration",
           "read_ranges", "read_track", "track_frame", "write_bench_report"]

PathArg = str | os.PathLike[str]
F = TypeVar("F", bound=Callable[..., Any])
# the CLI's option names in the messages of the checks the API shares, as the API spells them
API_NAMES = {"--tag-height": "tag_height", "--smooth": "smooth", "--repeat": "repeat", "--max-gap": "max_gap",
             "--truth": "truth", "--path": "path", "--calibration": "calibration", "--site": "site",
             "--scoring": "scoring", "--force": "force=True", "--algo": "algo"}
_FLAG = re.compile(r"--[a-z][a-z-]*[a-z]")


def _api_names(text: str | None, names: dict[str, str] = API_NAMES) -> str | None:
    return None if text is None else _FLAG.sub(lambda m: names.get(m.group(0), m.group(0)), text)


def _api_errors(fn: F, names: dict[str, str] = API_NAMES) -> F:
    """``fn``'s :class:`UwbError` with the option names of its message and field spelled as the API's."""
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except UwbError as err:
            message, field = _api_names(err.message, names), _api_names(err.field, names)
            if (message, field) == (err.message, err.field):
                raise
            raise type(err)(message or "", source=err.source, line=err.line, field=field) from None
    return wrapper  # type: ignore[return-value]


def _bench_errors(fn: F) -> F:
    """:func:`_api_errors` for :func:`bench`, whose ``--algo`` is its ``methods``."""
    return _api_errors(fn, {**API_NAMES, "--algo": "methods"})


def _path(value: Any, name: str) -> str:
    """A path argument (``str``, ``pathlib.Path``, any ``os.PathLike``, ``bytes``) as a ``str``; anything else is
    a :class:`UwbError` naming the argument."""
    if isinstance(value, (str, bytes, os.PathLike)):
        path = os.fsdecode(value)
        if "\0" in path:  # what open() would raise as a ValueError
            raise UwbError(f"a path cannot hold a NUL byte, got {path!r}", field=name)
        if path:
            return path
        raise UwbError("an empty path", field=name)
    file = "the file's path" if name == "path" else f"the {name} file's path"  # site: "the site file's path"
    what = f"a DataFrame (the API reads files: give {file})" if hasattr(value, "columns") else type(value).__name__
    raise UwbError(f"needs a file path (str or pathlib.Path), got {what}", field=name)


def _paths(value: Any, name: str = "log") -> list[str]:
    """One path or several (a list, a tuple, any iterable of paths) as a non-empty list of ``str``."""
    if isinstance(value, (str, bytes, os.PathLike)) or not isinstance(value, Iterable) or hasattr(value, "shape"):
        return [_path(value, name)]
    paths = [_path(v, name) for v in value]
    if not paths:
        raise UwbError("no log given (an empty list)", field=name)
    return paths


def _logs(value: Any, name: str = "log") -> list[str]:
    """The logs of :func:`_paths` through the CLI's own input rule (:func:`uwbcli.io.many.expand_inputs`): a
    file named twice (``walk.csv`` and ``./walk.csv``) is an error, not its epochs twice; a pattern is
    expanded as ``uwb`` expands a quoted one."""
    from uwbcli.io.many import expand_inputs

    return expand_inputs(_paths(value, name))


def _log_name(paths: list[str]) -> str:
    return ", ".join(paths)


@_api_errors
def read_ranges(path: PathArg | Iterable[PathArg]) -> pd.DataFrame:
    """A range log (CSV or MCAP; several paths are joined in order) as a DataFrame: ``t`` (s), ``tag``,
    ``point`` (the reference point label, None where unlabelled), then one float column per anchor in metres
    (NaN = no range in that epoch). One row per epoch per tag, in file order. A log without epochs is a
    :class:`UwbError` naming it, as in ``uwb localize``."""
    import pandas as pd

    from uwbcli.io.rangelog import load_range_table

    infos: list[RangeLogInfo] = []
    table = load_range_table(_logs(path, "path"), infos=infos, require=True)
    frame = pd.DataFrame({"t": table.t, "tag": table.tags, "point": table.points})
    for j, anchor in enumerate(table.anchors):
        frame[anchor] = table.ranges[:, j]
    frame.attrs["warnings"] = _warn([w for info in infos for w in info.warnings()])  # a cut-short or damaged file
    return frame


@_api_errors
def track_frame(track: Track) -> pd.DataFrame:
    """A :class:`~uwbcli.model.Track` as a DataFrame with the track's columns (``t, tag, x, y, ..., status``)."""
    import pandas as pd

    from uwbcli.model import Track

    _check_type(track, Track, "track", "a uwbcli.model.Track")
    return pd.DataFrame({c: track.data[c] for c in track.columns}, columns=track.columns)


def _check_type(value: Any, kind: type, name: str, what: str) -> None:
    if not isinstance(value, kind):
        raise UwbError(f"needs {what}, got {type(value).__name__}", field=name)


def _method(algo: Any) -> str:
    _check_type(algo, str, "algo", "a method name (a str: ils, ckf-c, ...)")
    return str(algo).strip().lower()


@_api_errors
def read_track(path: PathArg) -> pd.DataFrame:
    """A track written by ``uwb localize`` (CSV or MCAP) as a DataFrame (see docs/formats.md for its columns;
    scripts keep ``status == "ok"``). An MCAP without a track (a range log) is a :class:`UwbError`."""
    from uwbcli.io.track import read_track as read

    return track_frame(read(_path(path, "path")))


@_api_errors
def localize(log: PathArg | Iterable[PathArg], site: PathArg, algo: str = "ckf-c", *,
             calibration: PathArg | None = None, tag_height: float | None = None, smooth: bool = False
             ) -> pd.DataFrame:
    """``uwb localize LOG --site SITE --algo ALGO`` on a whole log: the track as a DataFrame (one row per
    epoch, the method's columns). ``calibration``: a calibration table to apply (Eq. 5); ``smooth``: a filter's
    track RTS-smoothed. ``tag_height`` is checked as ``--tag-height`` is (a finite height, a 3D site); a log
    without epochs is an error, as in the CLI."""
    from uwbcli.io.calibration_file import read_calibration as read_cal
    from uwbcli.io.rangelog import load_range_table
    from uwbcli.io.site import read_site_for_ranges
    from uwbcli.localize import check_smooth, localize_table

    method = _method(algo)
    check_smooth(method, smooth)
    logs = _logs(log)
    site_path = _path(site, "site")
    cal = read_cal(_path(calibration, "calibration")) if calibration is not None else None
    site_read = read_site_for_ranges(site_path, tag_height)
    infos: list[RangeLogInfo] = []
    table = load_range_table(logs, infos=infos, require=True)
    track = localize_table(table, site_read, method, calibration=cal, tag_height=tag_height, smooth=smooth,
                           source=_log_name(logs))
    frame = track_frame(track)
    frame.attrs["warnings"] = _warn(_site_warning(cal, site_path) +
                                    _localize_warnings(infos, site_read, table, track, cal, _log_name(logs)))
    return frame


def _localize_warnings(infos: list[RangeLogInfo], site: Site, table: RangeTable, track: Track,
                      calibration: CalibrationTable | None, source: str) -> list[str]:
    """The lines `uwb localize` prints as warnings for a whole log: the reader's (a damaged or cut-short file),
    the site's geometry, the log's time (gaps, jumps back), the channels the calibration lacks, the track's
    notes (stale repeats dropped, a swap)."""
    from uwbcli.io.site import geometry_warnings
    from uwbcli.io.timecheck import table_time_warnings
    from uwbcli.model.calibration import missing_channels_warning

    missing = missing_channels_warning(track.missing_channels, past=True, table=calibration)
    return [*(w for info in infos for w in info.warnings()), *geometry_warnings(site),
            *(f"{source}: {w}" for w in table_time_warnings(table)), *([missing] if missing else []), *track.notes]


def _site_warning(calibration: CalibrationTable | None, site_path: str) -> list[str]:
    """The warning ``--calibration`` gives first when the table was fitted on another site file."""
    from uwbcli.io.calibration_file import site_mismatch_warning

    line = None if calibration is None else site_mismatch_warning(calibration, site_path)
    return [line] if line else []


def _warn(lines: list[str]) -> list[str]:
    """Each line as a :class:`~uwbcli.errors.UwbWarning` (what the CLI prints as ``uwb: warning:``), at the user's
    line: the first frame outside uwbcli (through :func:`_api_errors`' wrapper; ``skip_file_prefixes`` is 3.12's)."""
    import sys
    import warnings

    package, frame, level = os.path.dirname(os.path.abspath(__file__)) + os.sep, sys._getframe(0), 1
    while frame.f_back is not None and frame.f_code.co_filename.startswith(package):
        frame, level = frame.f_back, level + 1
    for line in lines:
        warnings.warn(line, UwbWarning, stacklevel=level)
    return lines


@_api_errors
def read_calibration(path: PathArg) -> pd.DataFrame:
    """A calibration table (``uwb calibrate``'s JSON) as a DataFrame, one row per channel: ``tag``, ``anchor``,
    ``scale_factor_error``, ``bias_m``, ``samples``, ``points``, ``before_mean_m``, ``before_std_m``,
    ``after_mean_m``, ``after_std_m`` and the channel's extra keys (e.g. ``bias_std_m``). The table-wide values
    (``common_bias_m``, ``method``, ...) are in ``frame.attrs``."""
    import pandas as pd

    from uwbcli.io.calibration_file import calibration_to_dict
    from uwbcli.io.calibration_file import read_calibration as read_cal

    doc = calibration_to_dict(read_cal(_path(path, "path")))
    rows = []
    for c in doc.get("channels", []):
        row = {k: v for k, v in c.items() if k not in ("before", "after")}
        for when in ("before", "after"):
            for k, v in (c.get(when) or {}).items():
                row[f"{when}_{k}"] = v
        rows.append(row)
    frame = pd.DataFrame(rows)
    frame.attrs.update({k: v for k, v in doc.items() if k != "channels"})
    return frame


def _method_rows(methods: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Report method entries flattened: ``statuses`` to ``status_<name>`` columns, a Monte Carlo figure's
    ``{"mean", "std", "min", "max"}`` to ``<figure>_mean`` ... columns."""
    rows = []
    for m in methods:
        row: dict[str, Any] = {}
        for key, value in m.items():
            if key == "statuses" and isinstance(value, dict):
                row.update({f"status_{k}": v for k, v in value.items()})
            elif isinstance(value, dict):
                row.update({f"{key}_{k}": v for k, v in value.items()})
            else:
                row[key] = value
        rows.append(row)
    return rows


def _report_frame(doc: dict[str, Any]) -> pd.DataFrame:
    import pandas as pd

    frame = pd.DataFrame(_method_rows(doc.get("methods", [])))
    if "name" in frame:
        frame = frame.set_index("name")
    frame.attrs.update({k: v for k, v in doc.items() if k != "methods"})
    return frame


@_api_errors
def read_bench_report(path: PathArg) -> pd.DataFrame:
    """A bench report (``uwb bench --json``, one log or Monte Carlo) as a DataFrame indexed by method name, one
    column per figure (``rmse_m``, ``p95_m``, ... ; Monte Carlo: ``rmse_m_mean``, ``rmse_m_std``, ...) and
    ``status_<name>`` counts; the report's other keys (log, truth, timing, ...) are in ``frame.attrs``.
    (``pd.read_json`` cannot read the report: its methods are nested in a document.)"""
    from uwbcli.io.jsonfile import read_json

    doc, source = read_json(_path(path, "path"))
    if not isinstance(doc, dict) or not str(doc.get("format", "")).startswith("uwb-bench"):
        raise UwbError("not a uwb bench report (format uwb-bench/1 or uwb-bench-monte-carlo/1)", source=source)
    return _report_frame(doc)


@_bench_errors
def bench(log: PathArg | Iterable[PathArg], site: PathArg, *, truth: PathArg | None = None,
          path: PathArg | None = None, methods: Sequence[str] | str = "all", calibration: PathArg | None = None,
          tag_height: float | None = None, repeat: int = 1, smooth: bool = False, scoring: str = "ok",
          max_gap: float | None = None) -> BenchResult:
    """``uwb bench``: every method in ``methods`` ("all", a comma list or a list) on the log, scored against a
    truth trajectory (``truth``; ``max_gap``: the seconds allowed between an estimate and its truth samples, as
    ``--max-gap``), a reference path (``path``), or the log's labelled reference points. Returns the
    :class:`~uwbcli.bench.result.BenchResult`; :func:`bench_table` and :func:`bench_figures` show it. The
    choices are checked by the CLI's own job (:func:`uwbcli.bench.files.bench_job`: truth or path, not both;
    ``max_gap`` with ``truth``; ``repeat`` 1..1000; known methods)."""
    from uwbcli.algorithms.base import Tuning
    from uwbcli.bench.files import bench_job
    from uwbcli.bench.runner import run_bench
    from uwbcli.io.rangelog import load_range_table

    logs, site_path = _logs(log), _path(site, "site")
    truth_path, path_path = (None if p is None else _path(p, k) for p, k in ((truth, "truth"), (path, "path")))
    cal_path = None if calibration is None else _path(calibration, "calibration")
    job = bench_job(site_path, methods, Tuning(), truth_path, path_path, max_gap, cal_path, None, tag_height, repeat,
                    smooth, scoring)  # type: ignore[arg-type]
    infos: list[RangeLogInfo] = []
    result = run_bench(load_range_table(logs, infos=infos, require=True), job.site, job.spec, list(job.methods),
                       log=_log_name(logs), site_name=job.site_name, tuning=job.tuning, calibration=job.calibration,
                       calibration_name=job.calibration_name, tag_height=job.tag_height, repeat=job.repeat,
                       smooth=job.smooth, scoring=job.scoring)
    # absolute: write_bench_report finds them again after an os.chdir
    result.inputs = [absolute(p) for p in (*logs, site_path, truth_path, path_path, cal_path) if p]
    _warn(_site_warning(job.calibration, site_path) + [w for info in infos for w in info.warnings()] +
          result.warnings)  # the CLI's `uwb: warning:` lines
    return result


def _bench_result(result: Any) -> BenchResult:
    from uwbcli.bench.result import BenchResult

    _check_type(result, BenchResult, "result", "a BenchResult (what api.bench returns)")
    return result


@_api_errors
def bench_table(result: BenchResult) -> pd.DataFrame:
    """A bench result as a DataFrame indexed by method (best first): the figures of its JSON report."""
    from uwbcli.bench.report import to_json

    return _report_frame(to_json(_bench_result(result)))


@_api_errors
def write_bench_report(result: BenchResult, path: PathArg, *, force: bool = False) -> None:
    """Write a bench result as ``uwb bench --json`` does (format ``uwb-bench/1``; ``-`` for stdout). One of the
    files the bench read (its log, site, truth, path, calibration) is refused (UwbError), as the CLI refuses
    ``--json walk.csv``; so is a recording (an MCAP ``uwb record`` wrote) or any range log (CSV or MCAP) unless
    ``force``, as the CLI's ``--force``; any other file there is replaced."""
    from uwbcli.bench.report import to_json
    from uwbcli.io.jsonfile import write_json
    from uwbcli.io.recording_guard import forcing
    from uwbcli.io.streams import refuse_input_as_output

    result, out = _bench_result(result), _path(path, "path")
    with forcing(force, switch="force=True"):
        refuse_input_as_output(out, result.inputs)
        write_json(to_json(result), out)


@_api_errors
def bench_figures(result: BenchResult) -> dict[str, Figure]:
    """The bench figures by name (tracks, biases, error_cdf, error_time, time_per_epoch; those that apply), as
    matplotlib Figures made without pyplot: show one in a notebook by leaving it last in a cell, save it with
    ``fig.savefig("cdf.svg")``. Needs matplotlib (``pip install 'uwbcli[plot]'``)."""
    from uwbcli.bench.plots import figures

    return figures(_bench_result(result))
