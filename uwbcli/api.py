"""The Python API (docs/python-api.md): uwb's files and stages as pandas DataFrames and matplotlib Figures.

Everything here is what the CLI runs, called without click and without printing::

    from uwbcli import api
    ranges = api.read_ranges("samples/sim/walk.csv")          # t, tag, point, one column per anchor (m)
    track = api.localize("samples/sim/walk.csv", "samples/sim/site.json", algo="ckf-c")
    result = api.bench("samples/sim/walk.csv", "samples/sim/site.json", truth="samples/sim/truth.csv")
    api.bench_table(result)                                    # one row per method
    api.bench_figures(result)["error_cdf"]                     # a Figure; pyplot's state is never touched

A bad file raises :class:`uwbcli.errors.UwbError` (its message names the file, line and field). pandas is a
dependency of uwbcli; the figures need matplotlib (the ``plot`` extra).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from uwbcli.bench.result import BenchResult
    from uwbcli.model import Track

__all__ = ["bench", "bench_figures", "bench_table", "localize", "read_bench_report", "read_calibration",
           "read_ranges", "read_track", "track_frame", "write_bench_report"]


def read_ranges(path: str | Iterable[str]) -> pd.DataFrame:
    """A range log (CSV or MCAP; several paths are joined in order) as a DataFrame: ``t`` (s), ``tag``,
    ``point`` (the reference point label, None where unlabelled), then one float column per anchor in metres
    (NaN = no range in that epoch). One row per epoch per tag, in file order."""
    import pandas as pd

    from uwbcli.io.rangelog import load_range_table

    table = load_range_table(path)
    frame = pd.DataFrame({"t": table.t, "tag": table.tags, "point": table.points})
    for j, anchor in enumerate(table.anchors):
        frame[anchor] = table.ranges[:, j]
    return frame


def track_frame(track: Track) -> pd.DataFrame:
    """A :class:`~uwbcli.model.Track` as a DataFrame with the track's columns (``t, tag, x, y, ..., status``)."""
    import pandas as pd

    return pd.DataFrame({c: track.data[c] for c in track.columns}, columns=track.columns)


def read_track(path: str) -> pd.DataFrame:
    """A track written by ``uwb localize`` (CSV or MCAP) as a DataFrame (see docs/formats.md for its columns;
    scripts keep ``status == "ok"``)."""
    from uwbcli.io.track import read_track as read

    return track_frame(read(path))


def localize(log: str | Iterable[str], site: str, algo: str = "ckf-c", *, calibration: str | None = None,
             tag_height: float | None = None, smooth: bool = False) -> pd.DataFrame:
    """``uwb localize LOG --site SITE --algo ALGO`` on a whole log: the track as a DataFrame (one row per
    epoch, the method's columns). ``calibration``: a calibration table to apply (Eq. 5); ``smooth``: a filter's
    track RTS-smoothed."""
    from uwbcli.io.calibration_file import read_calibration as read_cal
    from uwbcli.io.rangelog import load_range_table
    from uwbcli.io.site import read_site
    from uwbcli.localize import check_smooth, localize_table

    check_smooth(algo, smooth)
    cal = read_cal(calibration) if calibration else None
    return track_frame(localize_table(load_range_table(log), read_site(site), algo.lower(), calibration=cal,
                                      tag_height=tag_height, smooth=smooth))


def read_calibration(path: str) -> pd.DataFrame:
    """A calibration table (``uwb calibrate``'s JSON) as a DataFrame, one row per channel: ``tag``, ``anchor``,
    ``scale_factor_error``, ``bias_m``, ``samples``, ``points``, ``before_mean_m``, ``before_std_m``,
    ``after_mean_m``, ``after_std_m`` and the channel's extra keys (e.g. ``bias_std_m``). The table-wide values
    (``common_bias_m``, ``method``, ...) are in ``frame.attrs``."""
    import pandas as pd

    from uwbcli.io.calibration_file import calibration_to_dict
    from uwbcli.io.calibration_file import read_calibration as read_cal

    doc = calibration_to_dict(read_cal(path))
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


def read_bench_report(path: str) -> pd.DataFrame:
    """A bench report (``uwb bench --json``, one log or Monte Carlo) as a DataFrame indexed by method name, one
    column per figure (``rmse_m``, ``p95_m``, ... ; Monte Carlo: ``rmse_m_mean``, ``rmse_m_std``, ...) and
    ``status_<name>`` counts; the report's other keys (log, truth, timing, ...) are in ``frame.attrs``.
    (``pd.read_json`` cannot read the report: its methods are nested in a document.)"""
    from uwbcli.errors import UwbError
    from uwbcli.io.jsonfile import read_json

    doc, source = read_json(path)
    if not isinstance(doc, dict) or not str(doc.get("format", "")).startswith("uwb-bench"):
        raise UwbError("not a uwb bench report (format uwb-bench/1 or uwb-bench-monte-carlo/1)", source=source)
    return _report_frame(doc)


def bench(log: str | Iterable[str], site: str, *, truth: str | None = None, path: str | None = None,
          methods: Sequence[str] | str = "all", calibration: str | None = None, tag_height: float | None = None,
          repeat: int = 1, smooth: bool = False, scoring: str = "ok") -> BenchResult:
    """``uwb bench``: every method in ``methods`` ("all", a comma list or a list) on the log, scored against a
    truth trajectory (``truth``), a reference path (``path``), or the log's labelled reference points. Returns
    the :class:`~uwbcli.bench.result.BenchResult`; :func:`bench_table` and :func:`bench_figures` show it."""
    from uwbcli.algorithms import METHOD_NAMES
    from uwbcli.bench.runner import run_bench
    from uwbcli.bench.truth_match import TruthSpec
    from uwbcli.io.calibration_file import read_calibration as read_cal
    from uwbcli.io.rangelog import load_range_table
    from uwbcli.io.site import read_site
    from uwbcli.io.truth import read_path_csv, read_truth_csv

    names = list(METHOD_NAMES) if methods == "all" else (
        [m.strip().lower() for m in methods.split(",")] if isinstance(methods, str) else [m.lower() for m in methods])
    if truth:
        spec = TruthSpec(trajectory=read_truth_csv(truth))
    elif path:
        spec = TruthSpec(path=read_path_csv(path), path_source=path)
    else:
        spec = TruthSpec()
    name = log if isinstance(log, str) else ", ".join(log)
    return run_bench(load_range_table(log), read_site(site), spec, names, log=name, site_name=site,
                     calibration=read_cal(calibration) if calibration else None, calibration_name=calibration,
                     tag_height=tag_height, repeat=repeat, smooth=smooth, scoring=scoring)  # type: ignore[arg-type]


def bench_table(result: BenchResult) -> pd.DataFrame:
    """A bench result as a DataFrame indexed by method (best first): the figures of its JSON report."""
    from uwbcli.bench.report import to_json

    return _report_frame(to_json(result))


def write_bench_report(result: BenchResult, path: str, *, force: bool = False) -> None:
    """Write a bench result as ``uwb bench --json`` does (format ``uwb-bench/1``; ``-`` for stdout). A recording
    (an MCAP ``uwb record`` wrote) at ``path`` is refused (UwbError) unless ``force``, as the CLI's ``--force``;
    any other file there is replaced."""
    from uwbcli.bench.report import to_json
    from uwbcli.io.jsonfile import write_json
    from uwbcli.io.recording_guard import forcing

    with forcing(force, switch="force=True"):
        write_json(to_json(result), path)


def bench_figures(result: BenchResult) -> dict[str, Figure]:
    """The bench figures by name (tracks, biases, error_cdf, error_time, time_per_epoch; those that apply), as
    matplotlib Figures made without pyplot: show one in a notebook by leaving it last in a cell, save it with
    ``fig.savefig("cdf.svg")``. Needs matplotlib (``pip install 'uwbcli[plot]'``)."""
    from uwbcli.bench.plots import figures

    return figures(result)
