"""What to simulate: the paper's setting (Table 1 channel errors, its room) or a named preset, with faults."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from uwbcli.errors import UwbError
from uwbcli.model import Site
from uwbcli.simulate.faults import (
    BlockedAnchor,
    Gap,
    MisplacedAnchor,
    NearZeroRanges,
    SpikeBurst,
    StaleRange,
    SwappedAnchors,
    TimeJump,
)

if TYPE_CHECKING:
    import numpy as np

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
    stale: list[StaleRange] = field(default_factory=list)
    swaps: list[SwappedAnchors] = field(default_factory=list)
    misplaced: list[MisplacedAnchor] = field(default_factory=list)  # the site file's anchors moved (site())
    static_xy: tuple[float, float] | None = None  # the tag stands still here for the whole run (walk mode)

    @classmethod
    def high_anchors(cls, **overrides: Any) -> Scenario:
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
        for name in ("near_zero", "bursts", "blocked", "gaps", "time_jumps", "stale", "swaps", "misplaced"):
            base[name] = list(base.get(name, [])) + list(overrides.pop(name, []))
        base.update(overrides)
        return cls(**base)

    @property
    def has_faults(self) -> bool:
        return bool(self.near_zero or self.bursts or self.blocked or self.gaps or self.time_jumps or self.stale
                    or self.swaps or self.misplaced)

    def faults_description(self) -> list[dict[str, Any]]:
        """The injected faults as errors.json lists them (one dict each: its kind and fields)."""
        from dataclasses import asdict

        out: list[dict[str, Any]] = []
        for kind, items in (("near_zero", self.near_zero), ("spike_burst", self.bursts),
                            ("blocked", self.blocked), ("gap", self.gaps), ("time_jump", self.time_jumps),
                            ("stale", self.stale), ("swap", self.swaps),
                            ("misplaced", self.misplaced)):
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
                raise UwbError(f"unknown anchor {anchor!r} (anchors: {', '.join(self.anchors)})", field=what)

        for f in self.near_zero:
            known(f.anchor, "near-zero ranges")
            if not 0.0 < f.share < 1.0 or f.value_m < 0:
                raise UwbError(f"{f.anchor}: share must be in (0, 1) and the value >= 0", field="near-zero ranges")
        windows: list[tuple[str, SpikeBurst | StaleRange]] = [("spike burst", b) for b in self.bursts]
        for what, w in windows + [("stale ranges", st) for st in self.stale]:
            known(w.anchor, what)
            if w.duration_s <= 0:
                raise UwbError(f"{w.anchor}: the duration must be positive, got {w.duration_s}", field=what)
        for k in self.blocked:
            known(k.anchor, "blocked anchor")
            if not k.end_s > k.start_s or not 0 <= k.low_m <= k.high_m or k.shape not in ("uniform", "exponential"):
                raise UwbError(f"{k.anchor}: needs start < end, 0 <= low <= high and a shape uniform or "
                               "exponential", field="blocked anchor")
        for g in self.gaps:
            if g.duration_s <= 0:
                raise UwbError(f"at {g.start_s} s: the duration must be positive, got {g.duration_s}", field="gap")
        for j in self.time_jumps:
            if j.back_s <= 0:
                raise UwbError(f"at {j.at_s} s: the jump back must be positive, got {j.back_s}", field="time jump")
        for sw in self.swaps:
            known(sw.first, "swapped anchors")
            known(sw.second, "swapped anchors")
            if sw.first == sw.second:
                raise UwbError(f"{sw.first} with itself", field="swapped anchors")
        swapped = [a for sw in self.swaps for a in (sw.first, sw.second)]
        again = sorted({a for a in swapped if swapped.count(a) > 1})
        if again:  # `--swap A0,A1 --swap A0,A1` undid the first: a log with no swap, and a scenario saying there is one
            raise UwbError(f"{', '.join(again)} in more than one swap: each anchor at most once",
                           field="swapped anchors")
        for mp in self.misplaced:
            known(mp.anchor, "misplaced anchor")
        if len({mp.anchor for mp in self.misplaced}) < len(self.misplaced):
            raise UwbError("each anchor at most once", field="misplaced anchor")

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
        """The site file as written: the true anchors, except the misplaced ones (moved by their offsets)."""
        anchors = dict(self.anchors)
        for mp in self.misplaced:
            x, y, *z = anchors[mp.anchor]
            anchors[mp.anchor] = (round(x + mp.dx_m, 6), round(y + mp.dy_m, 6), *z)
        return Site(
            anchors=anchors,
            reference_points=dict(reference_points or {}),
            tag_height=self.tag_height if self.dim == 3 else None,
            extra={"source": f"uwb simulate (seed {self.seed})"},
        )

    @property
    def dim(self) -> int:
        return len(next(iter(self.anchors.values())))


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
                   height: float | None = None, height_step: float = 0.3) -> dict[str, tuple[float, ...]]:
    """Anchor positions: ``paper`` (3 anchors as above, more on the room's edges), ``corners``, ``circle``;
    with a ``height``, the odd-numbered anchors ``height_step`` lower (two levels: a ceiling and a lower row)."""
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
    # alternate heights so that the 3D geometry is not degenerate
    return {f"A{k}": (round(x, 4), round(y, 4), round(height - height_step * (k % 2), 4))
            for k, (x, y) in enumerate(xy)}


def loop_polyline(loop: tuple[float, float, float, float], radius: float, points_per_corner: int = 12) -> np.ndarray:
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
