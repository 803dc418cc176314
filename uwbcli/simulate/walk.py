"""Running a scenario: the walk (paper section 4.2) and the calibration sessions (section 4.1), Eq. 2 ranges."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from uwbcli.errors import UwbError
from uwbcli.model import Epoch, Site
from uwbcli.simulate.faults import FAULT_SEED
from uwbcli.simulate.scenario import ChannelErrors, LogFormats, Scenario, SimMode, loop_polyline

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np

    from uwbcli.io.mcap_write_fast import Compression
    from uwbcli.io.rangelog import RangeLogFormat
    from uwbcli.model import CalibrationTable


@dataclass
class Simulation:
    """A simulated log: its site, epochs (file order), truth per epoch and the loop as a reference path."""

    site: Site
    epochs: list[Epoch]
    truth_t: np.ndarray
    truth_tag: list[str]
    truth_xyz: np.ndarray  # (n, 2) or (n, 3)
    path_xy: np.ndarray  # the walking loop as a closed polyline (k, 2)
    errors: dict[tuple[str, str], ChannelErrors]
    faults: list[dict[str, Any]] = field(default_factory=list)  # Scenario.faults_description() (walk mode)

    def errors_table(self) -> CalibrationTable:
        """The injected errors as a calibration table (``uwb simulate``'s errors.json: the ideal calibration)."""
        from uwbcli.model import CalibrationTable, ChannelCalibration

        return CalibrationTable(
            channels=[ChannelCalibration(tag=g, anchor=a, scale_factor_error=e.scale_factor_error, bias_m=e.bias_m,
                                         extra={"noise_std_m": e.noise_std_m}) for (g, a), e in self.errors.items()],
            extra={"method": "injected by uwb simulate", **({"faults": self.faults} if self.faults else {})})

    def write_log(self, path: str, fmt: RangeLogFormat, compression: Compression = "zstd") -> None:
        """The range log alone, CSV (site anchor order) or MCAP (chunks ``compression``'s), to a path or ``-``."""
        from uwbcli.io.rangelog_write import write_range_log

        write_range_log(self.epochs, path, fmt, self.site.anchor_ids if fmt == "csv" else None, compression)

    def write_files(self, out_dir: str, mode: SimMode, log_formats: LogFormats = "both",
                    compression: Compression = "zstd") -> list[str]:
        """The files :func:`~uwbcli.simulate.files.simulated_file_names` names: site.json, the log (``walk`` or
        ``calibration`` .mcap / .csv; MCAP chunks ``compression``'s), truth.csv, path.csv (walk) and errors.json
        into ``out_dir`` (created); returns the names written, in order. Files already there are replaced: the
        CLI refuses first (:func:`~uwbcli.simulate.files.refuse_existing_files`)."""
        import os

        from uwbcli.io.calibration_file import write_calibration
        from uwbcli.io.site import write_site
        from uwbcli.io.truth import write_path_csv, write_truth_csv
        from uwbcli.simulate.files import simulated_file_names

        try:
            os.makedirs(out_dir, exist_ok=True)
        except OSError as err:
            raise UwbError(f"cannot create the folder: {err.strerror}", source=out_dir) from None
        multi_tag = len(set(self.truth_tag)) > 1
        writers: dict[str, Callable[[str], None]] = {
            "site.json": lambda p: write_site(self.site, p),
            f"{mode}.mcap": lambda p: self.write_log(p, "mcap", compression),
            f"{mode}.csv": lambda p: self.write_log(p, "csv", compression),
            "truth.csv": lambda p: write_truth_csv(p, self.truth_t, self.truth_xyz,
                                                   self.truth_tag if multi_tag else None),
            "path.csv": lambda p: write_path_csv(p, self.path_xy),
            "errors.json": lambda p: write_calibration(self.errors_table(), p)}
        written = simulated_file_names(mode, log_formats)
        for name in written:
            writers[name](os.path.join(out_dir, name))
        return written


def _positions_along(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s`` (wrapped) along a closed polyline."""
    import numpy as np

    seg = np.hypot(*np.diff(path, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.mod(s, cum[-1])
    return np.column_stack([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])])


def _measure(rng: np.random.Generator, true_range: np.ndarray, err: ChannelErrors, scn: Scenario) -> np.ndarray:
    """Eq. (2): (1 + dSF) r + B + u, plus NLOS excess and dropouts; millimetre resolution; NaN = no range."""
    import numpy as np

    n = true_range.shape[0]
    r = (1.0 + err.scale_factor_error) * true_range + err.bias_m + rng.normal(0.0, err.noise_std_m, n)
    if scn.nlos_rate > 0:
        nlos = rng.random(n) < scn.nlos_rate
        r = r + nlos * rng.exponential(scn.nlos_mean_m, n)
    if scn.dropout_rate > 0:
        r[rng.random(n) < scn.dropout_rate] = np.nan
    return np.round(np.maximum(r, 0.0), 3)


def _microseconds(t: np.ndarray) -> np.ndarray:
    """Times as a log holds them (microsecond resolution); the log and its truth share these values."""
    import numpy as np

    return np.round(t, 6)


def _epochs_from(t: np.ndarray, tags: list[str], ranges: np.ndarray, anchors: list[str],
                 points: list[str | None]) -> list[Epoch]:
    out = []
    for i in range(len(t)):
        row = {a: float(r) for a, r in zip(anchors, ranges[i]) if r == r}
        out.append(Epoch(t=float(t[i]), tag=tags[i], ranges=row, point=points[i]))
    return out


def _horizontal_to_true_ranges(scn: Scenario, xy: np.ndarray, anchor_xyz: np.ndarray) -> np.ndarray:
    """True tag-anchor distances (n, m): 3D when the anchors have z (the tag at ``tag_height``)."""
    import numpy as np

    d = xy[:, None, :2] - anchor_xyz[None, :, :2]
    sq = (d ** 2).sum(axis=2)
    if anchor_xyz.shape[1] == 3:
        sq = sq + (anchor_xyz[None, :, 2] - scn.tag_height) ** 2
    return np.sqrt(sq)


def simulate_walk(scn: Scenario | None = None) -> Simulation:
    """The paper's walking test: each tag walks the loop at about ``speed_mps``, reporting at ``rate_hz``."""
    import numpy as np

    scn = scn or Scenario()
    rng = np.random.default_rng(scn.seed)
    anchors = list(scn.anchors)
    anchor_xyz = np.array([scn.anchors[a] for a in anchors], dtype=float)
    path = loop_polyline(scn.loop, scn.corner_radius_m)
    n = int(round(scn.duration_s * scn.rate_hz))
    period = 1.0 / scn.rate_hz
    slot = period / max(len(scn.tags), 1)
    all_t, all_tag, all_xy, all_r = [], [], [], []
    for k, tag in enumerate(scn.tags):
        nominal = np.arange(n) * period + k * slot
        t = nominal + rng.normal(0.0, scn.time_jitter_s, n)
        t = np.maximum.accumulate(np.maximum(t, nominal - 0.45 * slot))  # reports stay in order
        # walking speed varies slowly around the mean (a person's pace), always forward
        phase = rng.uniform(0, 2 * math.pi)
        speed = scn.speed_mps * (1.0 + 0.15 * np.sin(2 * math.pi * t / 7.0 + phase))
        s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
        s += k * 1.5  # tags start 1.5 m apart along the loop
        xy = _positions_along(path, s) if scn.static_xy is None else np.tile(np.array(scn.static_xy, float), (n, 1))
        keep = rng.random(n) >= scn.epoch_loss_rate
        t, xy = t[keep], xy[keep]
        true_r = _horizontal_to_true_ranges(scn, xy, anchor_xyz)
        meas = np.column_stack([_measure(rng, true_r[:, j], scn.channel_errors(tag, a), scn)
                                for j, a in enumerate(anchors)])
        all_t.append(t)
        all_tag.extend([tag] * len(t))
        all_xy.append(xy)
        all_r.append(meas)
    t = np.concatenate(all_t)
    xy = np.concatenate(all_xy)
    ranges = np.concatenate(all_r)
    order = np.argsort(t, kind="stable")
    tags = [all_tag[i] for i in order]
    t, xy, ranges = t[order], xy[order], ranges[order]
    if scn.has_faults:
        t, tags, xy, ranges = inject_faults(scn, t, tags, xy, ranges, anchors)
    t = _microseconds(t + scn.t0)
    truth = xy if scn.dim == 2 else np.column_stack([xy, np.full(len(xy), scn.tag_height)])
    errors = {(g, a): scn.channel_errors(g, a) for g in scn.tags for a in anchors}
    site = scn.site(reference_points_for(scn))  # the same room's surveyed points as the calibration mode's
    return Simulation(site, _epochs_from(t, tags, ranges, anchors, [None] * len(t)),
                      t, tags, truth, path, errors, scn.faults_description())


def reference_points_for(scn: Scenario, count: int = 10) -> dict[str, tuple[float, ...]]:
    """Surveyed points spread over the area (a grid jittered deterministically), at varied anchor distances."""
    x0, y0, x1, y1 = scn.loop
    cols = max(2, int(math.ceil(math.sqrt(count * (x1 - x0) / (y1 - y0)))))
    rows = max(2, int(math.ceil(count / cols)))
    points: dict[str, tuple[float, ...]] = {}
    k = 0
    for r in range(rows):
        for c in range(cols):
            if k == count:
                break
            x = x0 - 1.0 + (x1 - x0 + 2.0) * (c + 0.5 + 0.2 * math.sin(3.1 * k)) / cols
            y = y0 - 0.8 + (y1 - y0 + 1.6) * (r + 0.5 + 0.2 * math.cos(2.3 * k)) / rows
            coords: tuple[float, ...] = (round(x, 3), round(y, 3))
            if scn.dim == 3:
                assert scn.tag_height is not None  # a 3D scenario has one (Scenario checks it)
                coords = coords + (scn.tag_height,)
            points[f"P{k + 1:02d}"] = coords
            k += 1
    return points


def simulate_calibration(scn: Scenario | None = None, points: int = 10, epochs_per_point: int = 70,
                         gap_s: float = 20.0) -> Simulation:
    """Section 4.1: the tag stands on each surveyed point for ``epochs_per_point`` epochs, labelled ``point``."""
    import numpy as np

    scn = scn or Scenario()
    rng = np.random.default_rng(scn.seed + 1)
    refs = reference_points_for(scn, points)
    anchors = list(scn.anchors)
    anchor_xyz = np.array([scn.anchors[a] for a in anchors], dtype=float)
    epochs: list[Epoch] = []
    t_all, tag_all, xyz_all = [], [], []
    start = 0.0
    period = 1.0 / scn.rate_hz
    for point_id, coords in refs.items():
        for tag in scn.tags:
            xy = np.tile(np.array(coords[:2]), (epochs_per_point, 1))
            t = start + np.arange(epochs_per_point) * period + rng.normal(0.0, scn.time_jitter_s, epochs_per_point)
            t = np.maximum.accumulate(t)
            true_r = _horizontal_to_true_ranges(scn, xy, anchor_xyz)
            meas = np.column_stack([_measure(rng, true_r[:, j], scn.channel_errors(tag, a), scn)
                                    for j, a in enumerate(anchors)])
            label = point_id if len(scn.tags) == 1 else point_id  # the same surveyed point for every tag
            t_log = _microseconds(t + scn.t0)
            epochs.extend(_epochs_from(t_log, [tag] * len(t), meas, anchors, [label] * len(t)))
            t_all.append(t_log)
            tag_all.extend([tag] * len(t))
            xyz_all.append(np.tile(np.array(coords), (epochs_per_point, 1)))
            start = float(t[-1]) + period
        start += gap_s  # walking to the next point
    errors = {(g, a): scn.channel_errors(g, a) for g in scn.tags for a in anchors}
    return Simulation(scn.site(refs), epochs, np.concatenate(t_all), tag_all,
                      np.concatenate(xyz_all), loop_polyline(scn.loop, scn.corner_radius_m), errors)


def inject_faults(scn: Scenario, t: np.ndarray, tags: list[str], xy: np.ndarray, ranges: np.ndarray,
                   anchors: list[str]) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray]:
    """The scenario's faults on the merged walk (``t`` in seconds from the start, before ``t0``): range faults
    first (on the times as simulated), then gaps (epochs removed), then backward time jumps."""
    import numpy as np

    rng = np.random.default_rng([scn.seed, FAULT_SEED])
    ranges = ranges.copy()
    n = len(t)
    col = {a: j for j, a in enumerate(anchors)}
    for f in scn.near_zero:
        j = col[f.anchor]
        hit = (rng.random(n) < f.share) & np.isfinite(ranges[:, j])
        ranges[hit, j] = f.value_m
    for b in scn.bursts:
        j = col[b.anchor]
        inside = (t >= b.start_s) & (t < b.start_s + b.duration_s) & np.isfinite(ranges[:, j])
        ranges[inside, j] += b.spike_m
    for k in scn.blocked:
        j = col[k.anchor]
        inside = (t >= k.start_s) & (t < k.end_s) & np.isfinite(ranges[:, j])
        if k.shape == "uniform":
            excess = rng.uniform(k.low_m, k.high_m, n)
        else:
            excess = k.low_m + rng.exponential(max((k.high_m - k.low_m) / 2.0, 1e-12), n)
        ranges[inside, j] += excess[inside]
    ranges = np.round(ranges, 3)
    for st in scn.stale:  # per tag: the value before the window, repeated on every epoch of the window
        j = col[st.anchor]
        for tag in dict.fromkeys(tags):
            mine = np.array([g == tag for g in tags])
            before = np.flatnonzero(mine & (t < st.start_s) & np.isfinite(ranges[:, j]))
            if len(before):
                inside = mine & (t >= st.start_s) & (t < st.start_s + st.duration_s)
                ranges[inside, j] = ranges[before[-1], j]
    for sw in scn.swaps:
        first, second = col[sw.first], col[sw.second]
        ranges[:, [first, second]] = ranges[:, [second, first]]
    keep = np.ones(n, dtype=bool)
    for g in scn.gaps:
        keep &= ~((t >= g.start_s) & (t < g.start_s + g.duration_s))
    t, xy, ranges = t[keep], xy[keep], ranges[keep]
    tags = [tag for tag, k in zip(tags, keep) if k]
    shifted = t.copy()
    for jump in scn.time_jumps:
        shifted[t >= jump.at_s] -= jump.back_s
    return shifted, tags, xy, ranges
