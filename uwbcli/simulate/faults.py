"""The real-world faults a simulated walk can carry (issue 13), each placed where its fields say, in seconds
from the start of the run, drawn from their own generator (see the package docstring)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal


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


@dataclass(frozen=True)
class StaleRange:
    """A logger repeating ``anchor``'s last range before ``start_s`` for ``duration_s`` seconds (the anchor dropped
    out and the logger kept its old value): every range of the window is that one value, bit for bit."""

    anchor: str
    start_s: float
    duration_s: float


@dataclass(frozen=True)
class SwappedAnchors:
    """The log's ranges of anchors ``first`` and ``second`` exchanged (the site has their positions swapped)."""

    first: str
    second: str


@dataclass(frozen=True)
class MisplacedAnchor:
    """A mis-surveyed anchor: the site file has ``anchor`` moved by (``dx_m``, ``dy_m``) while the ranges are
    measured from its true position (the walk, truth and errors.json are those of the true site)."""

    anchor: str
    dx_m: float
    dy_m: float


FAULT_SEED = 13  # the faults' generator: default_rng([seed, FAULT_SEED]) (the walk's own stream is untouched)
