"""Simulated scenarios with known truth: the paper's walk (section 4.2) and calibration sessions (section 4.1).

Ranges follow the paper's measurement model, Eq. (2):

    r_meas = (1 + dSF) * |p - a| + B + u (+ an NLOS excess, when asked),   u ~ N(0, sigma^2)

with the per-channel errors of Table 1 by default (channel M-1..M-3 = tag T0 to anchors A0..A2), rounded
to millimetres as a DW1000 board reports them. Everything is drawn from one seeded generator, so a seed
gives the same files on every machine.

Real-world faults (issue 13), each placed where its fields say, in seconds from the start of the run, drawn
from a second generator seeded from the same seed (a scenario without faults draws exactly what it drew
before they existed, so its files are byte-identical):

- :class:`NearZeroRanges`: a share of one anchor's ranges replaced by a near-zero value (0.07 m);
- :class:`SpikeBurst`: +K m on every range of one anchor for a duration;
- :class:`BlockedAnchor`: a positive NLOS excess on one anchor's ranges over a window (or the whole run),
  uniform in [low, high] (default 1-2 m) or ``low`` plus an exponential of mean ``(high - low) / 2``;
- :class:`Gap`: no epoch for a duration (the truth has none either);
- :class:`TimeJump`: from a time on, every epoch's ``t`` is ``back`` seconds earlier (a spliced log); the
  truth rows keep the log's times in the log's order (each row the true position of its epoch);
- ``static_xy``: the tag stands still there for the whole run;
- :meth:`Scenario.high_anchors`: the issue's 3D case (anchors 2.6 m above the tag), a named preset.

The injected faults are listed under ``faults`` in errors.json (the channel errors stay Eq. 2's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Sequence

from uwbcli.errors import UwbError
from uwbcli.model import Epoch, Site

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.io.rangelog import RangeLogFormat
    from uwbcli.model import CalibrationTable

# Table 1 of the paper: scale-factor error, bias (m), and ranging-noise std after calibration (m)
PAPER_CHANNEL_ERRORS: tuple[tuple[float, float, float], ...] = (
    (0.00744, 0.25933, 0.11301),
    (0.00829, 0.39504, 0.10288),
    (0.05141, 0.57882, 0.07336),
)

# The paper's room: three anchors around a walking area (the paper gives no coordinates; Fig. 2/4 show a
# room of about this size with the anchors at its edges).
PAPER_ANCHORS: dict[str, tuple[float, float]] = {"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (5.0, 8.0)}

# What to simulate, how the anchors stand, which log files to write
SimMode = Literal["walk", "calibration"]
Layout = Literal["paper", "corners", "circle"]
LogFormats = Literal["mcap", "csv", "both"]

DEFAULT_T0 = 1_765_584_000.0  # 2025-12-13 00:00:00 UTC: simulated logs carry Unix-like times


@dataclass(frozen=True)
class ChannelErrors:
    """One tag-anchor channel's non-calibration errors (Eq. 2)."""

    scale_factor_error: float
    bias_m: float
    noise_std_m: float


@dataclass(frozen=True)
class NearZeroRanges:
    """A share of one anchor's ranges replaced by ``value_m`` (a lone absurd range among metres)."""

    anchor: str
    share: float
    value_m: float = 0.07


@dataclass(frozen=True)
class SpikeBurst:
    """+``spike_m`` on every range of ``anchor`` from ``start_s`` for ``duration_s`` (seconds from the start)."""

    anchor: str
    start_s: float
    duration_s: float
    spike_m: float = 10.0


@dataclass(frozen=True)
class BlockedAnchor:
    """An anchor behind an obstacle from ``start_s`` to ``end_s``: every range gets a positive excess, uniform in
    [``low_m``, ``high_m``] or (``exponential``) ``low_m`` + an exponential of mean ``(high_m - low_m) / 2``."""

    anchor: str
    start_s: float = 0.0
    end_s: float = math.inf
    low_m: float = 1.0
    high_m: float = 2.0
    shape: Literal["uniform", "exponential"] = "uniform"


@dataclass(frozen=True)
class Gap:
    """No epoch from ``start_s`` for ``duration_s`` seconds."""

    start_s: float
    duration_s: float


@dataclass(frozen=True)
class TimeJump:
    """From ``at_s`` on, every epoch's time is ``back_s`` seconds earlier (a spliced log: t jumps back)."""

    at_s: float
    back_s: float


FAULT_SEED = 13  # the faults' generator: default_rng([seed, FAULT_SEED]) (the walk's own stream is untouched)
HIGH_ANCHORS_Z = 3.6
HIGH_ANCHORS_TAG_Z = 1.0


@dataclass
class Scenario:
    """Everything a simulation needs; defaults are the paper's setting (no fault)."""

    anchors: dict[str, tuple[float, ...]] = field(default_factory=lambda: dict(PAPER_ANCHORS))
    tags: list[str] = field(default_factory=lambda: ["T0"])
    rate_hz: float = 10.0
    duration_s: float = 60.0
    speed_mps: float = 1.0
    loop: tuple[float, float, float, float] = (2.0, 1.5, 8.0, 5.5)  # walking loop: x0, y0, x1, y1 (m)
    corner_radius_m: float = 0.8
    errors: dict[tuple[str, str], ChannelErrors] = field(default_factory=dict)  # (tag, anchor) -> errors
    noise_std_m: float | None = None  # overrides every channel's noise when set
    nlos_rate: float = 0.0  # share of ranges with a positive NLOS excess
    nlos_mean_m: float = 0.8  # mean of that excess (exponential, so always positive)
    dropout_rate: float = 0.0  # share of single ranges missing
    epoch_loss_rate: float = 0.0  # share of whole reports lost (sequence gaps)
    time_jitter_s: float = 0.002  # std of the timestamp jitter around the nominal superframe
    tag_height: float | None = None  # with 3D anchors: the tag's height (m)
    t0: float = DEFAULT_T0
    seed: int = 0
    near_zero: list[NearZeroRanges] = field(default_factory=list)
    bursts: list[SpikeBurst] = field(default_factory=list)
    blocked: list[BlockedAnchor] = field(default_factory=list)
    gaps: list[Gap] = field(default_factory=list)
    time_jumps: list[TimeJump] = field(default_factory=list)
    static_xy: tuple[float, float] | None = None  # the tag stands still here for the whole run (walk mode)

    @classmethod
    def high_anchors(cls, **overrides: Any) -> "Scenario":
        """Issue 13 item 5: 4 anchors at the corners of a 6 x 6 m room, z = 3.6 m, the tag at z = 1.0 m walking
        a loop inside; every channel a slant-range bias of -0.3 m (no scale-factor error), noise 0.05 m; 0.3 %
        of A1's ranges replaced by 0.07 m; one 0.5 s burst of +10 m on A2 at 30 s. ``overrides`` are
        Scenario fields (``tags``, ``seed``, ``duration_s`` ...); fault lists given are added to the preset's."""
        tags = list(overrides.pop("tags", ["T0"]))
        z = HIGH_ANCHORS_Z
        anchors: dict[str, tuple[float, ...]] = {"A0": (0.0, 0.0, z), "A1": (6.0, 0.0, z), "A2": (6.0, 6.0, z),
                                                 "A3": (0.0, 6.0, z)}
        errors = {(g, a): ChannelErrors(0.0, -0.3, 0.05) for g in tags for a in anchors}
        base: dict[str, Any] = dict(anchors=anchors, tags=tags, tag_height=HIGH_ANCHORS_TAG_Z,
                                    loop=(1.0, 1.0, 5.0, 5.0), errors=errors,
                                    near_zero=[NearZeroRanges("A1", 0.003, 0.07)],
                                    bursts=[SpikeBurst("A2", 30.0, 0.5, 10.0)])
        for name in ("near_zero", "bursts", "blocked", "gaps", "time_jumps"):
            base[name] = list(base.get(name, [])) + list(overrides.pop(name, []))
        base.update(overrides)
        return cls(**base)

    @property
    def has_faults(self) -> bool:
        return bool(self.near_zero or self.bursts or self.blocked or self.gaps or self.time_jumps)

    def faults_description(self) -> list[dict[str, Any]]:
        """The injected faults as errors.json lists them (one dict each: its kind and fields)."""
        from dataclasses import asdict

        out: list[dict[str, Any]] = []
        for kind, items in (("near_zero", self.near_zero), ("spike_burst", self.bursts),
                            ("blocked", self.blocked), ("gap", self.gaps), ("time_jump", self.time_jumps)):
            for item in items:
                fields = {k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in asdict(item).items()}
                out.append({"kind": kind, **fields})
        if self.static_xy is not None:
            out.append({"kind": "static", "x": self.static_xy[0], "y": self.static_xy[1]})
        return out

    def __post_init__(self) -> None:
        if len(self.anchors) < 3:
            raise UwbError(f"a scenario needs at least 3 anchors, has {len(self.anchors)}")
        if self.rate_hz <= 0 or self.duration_s <= 0:
            raise UwbError("rate and duration must be positive")
        for name in ("nlos_rate", "dropout_rate", "epoch_loss_rate"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise UwbError(f"{name.replace('_', ' ')} must be in [0, 1), got {value}")
        dims = {len(a) for a in self.anchors.values()}
        if dims == {3} and self.tag_height is None:
            raise UwbError("3D anchors need a tag height")
        self._check_faults()

    def _check_faults(self) -> None:
        def known(anchor: str, what: str) -> None:
            if anchor not in self.anchors:
                raise UwbError(f"{what}: unknown anchor {anchor!r} (anchors: {', '.join(self.anchors)})")

        for f in self.near_zero:
            known(f.anchor, "near-zero ranges")
            if not 0.0 < f.share < 1.0 or f.value_m < 0:
                raise UwbError(f"near-zero ranges on {f.anchor}: share must be in (0, 1) and the value >= 0")
        for b in self.bursts:
            known(b.anchor, "spike burst")
            if b.duration_s <= 0:
                raise UwbError(f"spike burst on {b.anchor}: the duration must be positive, got {b.duration_s}")
        for k in self.blocked:
            known(k.anchor, "blocked anchor")
            if not k.end_s > k.start_s or not 0 <= k.low_m <= k.high_m or k.shape not in ("uniform", "exponential"):
                raise UwbError(f"blocked anchor {k.anchor}: needs start < end, 0 <= low <= high and a shape "
                               "uniform or exponential")
        for g in self.gaps:
            if g.duration_s <= 0:
                raise UwbError(f"gap at {g.start_s} s: the duration must be positive, got {g.duration_s}")
        for j in self.time_jumps:
            if j.back_s <= 0:
                raise UwbError(f"time jump at {j.at_s} s: the jump back must be positive, got {j.back_s}")

    def channel_errors(self, tag: str, anchor: str) -> ChannelErrors:
        """The errors of one channel: given, else Table 1 (cycled over anchors; other tags perturbed)."""
        given = self.errors.get((tag, anchor))
        if given is None:
            j = list(self.anchors).index(anchor)
            k = self.tags.index(tag)
            sf, bias, noise = PAPER_CHANNEL_ERRORS[j % len(PAPER_CHANNEL_ERRORS)]
            if k or j >= len(PAPER_CHANNEL_ERRORS):
                # other channels of the same hardware: similar, positive, deterministic in (k, j)
                wiggle = math.sin(1.7 * (k + 1) + 2.3 * (j + 1))
                sf = sf * (1 + 0.3 * wiggle)
                bias = bias * (1 + 0.2 * wiggle)
            given = ChannelErrors(sf, bias, noise)
        if self.noise_std_m is not None:
            given = ChannelErrors(given.scale_factor_error, given.bias_m, self.noise_std_m)
        return given

    def override_errors(self, noise: Sequence[float] | None = None, scale_factor_error: Sequence[float] | None = None,
                        bias: Sequence[float] | None = None, no_errors: bool = False) -> None:
        """Set every channel's errors from per-anchor values (cycled when fewer are given; ``None`` keeps
        Table 1's); ``no_errors`` zeroes scale-factor error and bias (noise only)."""
        def pick(values: Sequence[float] | None, j: int, default: float) -> float:
            return default if values is None else values[j % len(values)]

        for tag in self.tags:
            for j, a in enumerate(self.anchors):
                base = self.channel_errors(tag, a)
                self.errors[(tag, a)] = ChannelErrors(
                    0.0 if no_errors else pick(scale_factor_error, j, base.scale_factor_error),
                    0.0 if no_errors else pick(bias, j, base.bias_m),
                    pick(noise, j, base.noise_std_m))

    def site(self, reference_points: dict[str, tuple[float, ...]] | None = None) -> Site:
        return Site(
            anchors=dict(self.anchors),
            reference_points=dict(reference_points or {}),
            tag_height=self.tag_height if self.dim == 3 else None,
            extra={"source": f"uwb simulate (seed {self.seed})"},
        )

    @property
    def dim(self) -> int:
        return len(next(iter(self.anchors.values())))


@dataclass
class Simulation:
    """A simulated log: its site, epochs (file order), truth per epoch and the loop as a reference path."""

    site: Site
    epochs: list[Epoch]
    truth_t: "np.ndarray"
    truth_tag: list[str]
    truth_xyz: "np.ndarray"  # (n, 2) or (n, 3)
    path_xy: "np.ndarray"  # the walking loop as a closed polyline (k, 2)
    errors: dict[tuple[str, str], ChannelErrors]
    faults: list[dict[str, Any]] = field(default_factory=list)  # Scenario.faults_description() (walk mode)

    def errors_table(self) -> "CalibrationTable":
        """The injected errors as a calibration table (``uwb simulate``'s errors.json: the ideal calibration)."""
        from uwbcli.model import CalibrationTable, ChannelCalibration

        return CalibrationTable(
            channels=[ChannelCalibration(tag=g, anchor=a, scale_factor_error=e.scale_factor_error, bias_m=e.bias_m,
                                         extra={"noise_std_m": e.noise_std_m}) for (g, a), e in self.errors.items()],
            extra={"method": "injected by uwb simulate", **({"faults": self.faults} if self.faults else {})})

    def write_log(self, path: str, fmt: "RangeLogFormat") -> None:
        """The range log alone, CSV (site anchor order) or MCAP, to a path or ``-``."""
        from uwbcli.io.rangelog import write_range_log

        write_range_log(self.epochs, path, fmt, self.site.anchor_ids if fmt == "csv" else None)

    def write_files(self, out_dir: str, mode: SimMode, log_formats: LogFormats = "both") -> list[str]:
        """site.json, the log (``walk`` or ``calibration`` .mcap / .csv), truth.csv, path.csv (walk) and
        errors.json into ``out_dir`` (created); returns the names written, in order."""
        import os

        from uwbcli.io.calibration_file import write_calibration
        from uwbcli.io.site import write_site
        from uwbcli.io.truth import write_path_csv, write_truth_csv

        try:
            os.makedirs(out_dir, exist_ok=True)
        except OSError as err:
            raise UwbError(f"cannot create the folder: {err.strerror}", source=out_dir) from None
        written: list[str] = []

        def target(name: str) -> str:
            written.append(name)
            return os.path.join(out_dir, name)

        write_site(self.site, target("site.json"))
        formats: tuple[RangeLogFormat, ...] = ("mcap", "csv") if log_formats == "both" else (log_formats,)
        for fmt in formats:
            self.write_log(target(f"{mode}.{fmt}"), fmt)
        multi_tag = len(set(self.truth_tag)) > 1
        write_truth_csv(target("truth.csv"), self.truth_t, self.truth_xyz, self.truth_tag if multi_tag else None)
        if mode == "walk":
            write_path_csv(target("path.csv"), self.path_xy)
        write_calibration(self.errors_table(), target("errors.json"))
        return written


# Named scenarios (``uwb simulate --scenario``, ``uwb bench --simulate --scenario``): name -> builder taking
# Scenario fields as keyword overrides
SCENARIO_PRESETS: dict[str, Any] = {"paper": Scenario, "high-anchors": Scenario.high_anchors}


def scenario_preset(name: str, **overrides: Any) -> Scenario:
    """The named scenario with ``overrides`` (Scenario fields)."""
    try:
        build = SCENARIO_PRESETS[name]
    except KeyError:
        raise UwbError(f"unknown scenario {name!r} (known: {', '.join(SCENARIO_PRESETS)})") from None
    return build(**overrides)


def layout_anchors(count: int, layout: Layout = "paper", size: tuple[float, float] = (10.0, 8.0),
                   height: float | None = None) -> dict[str, tuple[float, ...]]:
    """Anchor positions: ``paper`` (3 anchors as above, more on the room's edges), ``corners``, ``circle``."""
    w, h = size
    if layout == "paper" and count == 3:
        xy = [PAPER_ANCHORS[a] for a in ("A0", "A1", "A2")]
    elif layout in ("paper", "corners"):
        ring = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h), (w / 2, 0.0), (w, h / 2), (w / 2, h), (0.0, h / 2)]
        if count > len(ring):
            raise UwbError(f"layout {layout!r} has room for {len(ring)} anchors; use --layout circle")
        xy = ring[:count]
    elif layout == "circle":
        cx, cy, radius = w / 2, h / 2, min(w, h) / 2
        xy = [(cx + radius * math.cos(2 * math.pi * k / count), cy + radius * math.sin(2 * math.pi * k / count))
              for k in range(count)]
    else:
        raise UwbError(f"unknown anchor layout {layout!r} (paper, corners, circle)")
    if count < 3:
        raise UwbError(f"needs at least 3 anchors, asked for {count}")
    if height is None:
        return {f"A{k}": (round(x, 4), round(y, 4)) for k, (x, y) in enumerate(xy)}
    # alternate heights a little so that 3D geometry is not degenerate
    return {f"A{k}": (round(x, 4), round(y, 4), round(height - 0.3 * (k % 2), 4)) for k, (x, y) in enumerate(xy)}


def loop_polyline(loop: tuple[float, float, float, float], radius: float, points_per_corner: int = 12) -> "np.ndarray":
    """A closed rounded rectangle, counter-clockwise from its lower-left straight, as (k, 2) points."""
    import numpy as np

    x0, y0, x1, y1 = loop
    r = min(radius, (x1 - x0) / 2, (y1 - y0) / 2)
    corners = [(x1 - r, y0 + r, -90.0), (x1 - r, y1 - r, 0.0), (x0 + r, y1 - r, 90.0), (x0 + r, y0 + r, 180.0)]
    pts = [(x0 + r, y0)]
    for cx, cy, start in corners:
        for k in range(points_per_corner + 1):
            a = math.radians(start + 90.0 * k / points_per_corner)
            pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
    pts.append((x0 + r, y0))
    return np.array(pts)


def _positions_along(path: "np.ndarray", s: "np.ndarray") -> "np.ndarray":
    """Points at arc lengths ``s`` (wrapped) along a closed polyline."""
    import numpy as np

    seg = np.hypot(*np.diff(path, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.mod(s, cum[-1])
    return np.column_stack([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])])


def _measure(rng: "np.random.Generator", true_range: "np.ndarray", err: ChannelErrors, scn: Scenario) -> "np.ndarray":
    """Eq. (2): (1 + dSF) r + B + u, plus NLOS excess and dropouts; millimetre resolution; NaN = no range."""
    import numpy as np

    n = true_range.shape[0]
    r = (1.0 + err.scale_factor_error) * true_range + err.bias_m + rng.normal(0.0, err.noise_std_m, n)
    if scn.nlos_rate > 0:
        nlos = rng.random(n) < scn.nlos_rate
        r = r + nlos * rng.exponential(scn.nlos_mean_m, n)
    if scn.dropout_rate > 0:
        r[rng.random(n) < scn.dropout_rate] = np.nan
    r = np.round(np.maximum(r, 0.0), 3)
    return r


def _microseconds(t: "np.ndarray") -> "np.ndarray":
    """Times as a log holds them (microsecond resolution); the log and its truth share these values."""
    import numpy as np

    return np.round(t, 6)


def _epochs_from(t: "np.ndarray", tags: list[str], ranges: "np.ndarray", anchors: list[str],
                 points: list[str | None]) -> list[Epoch]:
    out = []
    for i in range(len(t)):
        row = {a: float(r) for a, r in zip(anchors, ranges[i]) if r == r}
        out.append(Epoch(t=float(t[i]), tag=tags[i], ranges=row, point=points[i]))
    return out


def _horizontal_to_true_ranges(scn: Scenario, xy: "np.ndarray", anchor_xyz: "np.ndarray") -> "np.ndarray":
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
        t, tags, xy, ranges = _inject_faults(scn, t, tags, xy, ranges, anchors)
    t = _microseconds(t + scn.t0)
    truth = xy if scn.dim == 2 else np.column_stack([xy, np.full(len(xy), scn.tag_height)])
    errors = {(g, a): scn.channel_errors(g, a) for g in scn.tags for a in anchors}
    site = scn.site(reference_points_for(scn))  # the same room's surveyed points as the calibration mode's
    return Simulation(site, _epochs_from(t, tags, ranges, anchors, [None] * len(t)),
                      t, tags, truth, path, errors, scn.faults_description())


def _inject_faults(scn: Scenario, t: "np.ndarray", tags: list[str], xy: "np.ndarray", ranges: "np.ndarray",
                   anchors: list[str]) -> tuple["np.ndarray", list[str], "np.ndarray", "np.ndarray"]:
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
    keep = np.ones(n, dtype=bool)
    for g in scn.gaps:
        keep &= ~((t >= g.start_s) & (t < g.start_s + g.duration_s))
    t, xy, ranges = t[keep], xy[keep], ranges[keep]
    tags = [tag for tag, k in zip(tags, keep) if k]
    shifted = t.copy()
    for jump in scn.time_jumps:
        shifted[t >= jump.at_s] -= jump.back_s
    return shifted, tags, xy, ranges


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
