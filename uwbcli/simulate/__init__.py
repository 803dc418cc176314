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
- :class:`StaleRange`: one anchor's last range repeated, bit for bit, over a window (a logger that kept the
  value of an anchor that dropped out);
- :class:`SwappedAnchors`: two anchors' ranges exchanged in the log (their positions swapped in the site);
- :class:`MisplacedAnchor`: a mis-surveyed anchor: the site file has it moved, the ranges are measured from
  where it is;
- ``static_xy``: the tag stands still there for the whole run;
- :meth:`Scenario.high_anchors`: the issue's 3D case (anchors 2.6 m above the tag), a named preset.

The injected faults are listed under ``faults`` in errors.json (the channel errors stay Eq. 2's).
"""

from uwbcli.simulate.faults import (
                                    FAULT_SEED,
                                    BlockedAnchor,
                                    Gap,
                                    MisplacedAnchor,
                                    NearZeroRanges,
                                    SpikeBurst,
                                    StaleRange,
                                    SwappedAnchors,
                                    TimeJump,
)
from uwbcli.simulate.scenario import (
                                    DEFAULT_T0,
                                    HIGH_ANCHORS_TAG_Z,
                                    HIGH_ANCHORS_Z,
                                    PAPER_ANCHORS,
                                    PAPER_CHANNEL_ERRORS,
                                    SCENARIO_PRESETS,
                                    ChannelErrors,
                                    Layout,
                                    LogFormats,
                                    Scenario,
                                    SimMode,
                                    layout_anchors,
                                    loop_polyline,
                                    scenario_preset,
)
from uwbcli.simulate.walk import Simulation, reference_points_for, simulate_calibration, simulate_walk

__all__ = ["DEFAULT_T0", "FAULT_SEED", "HIGH_ANCHORS_TAG_Z", "HIGH_ANCHORS_Z", "PAPER_ANCHORS", "PAPER_CHANNEL_ERRORS",
           "SCENARIO_PRESETS", "BlockedAnchor", "ChannelErrors", "Gap", "Layout", "LogFormats", "MisplacedAnchor",
           "NearZeroRanges",
           "Scenario", "SimMode", "Simulation", "SpikeBurst",
           "StaleRange", "SwappedAnchors", "TimeJump", "layout_anchors", "loop_polyline",
           "reference_points_for", "scenario_preset", "simulate_calibration", "simulate_walk"]
