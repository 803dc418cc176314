"""What a bench run returns (as evo's ``Result``): figures per method plus the arrays the plots need."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from uwbcli.bench.stats import Stat

TruthKind = Literal["trajectory", "path", "points"]  # what the estimates were scored against

if TYPE_CHECKING:
    import numpy as np


Progress = Callable[[int, int, str], None]  # progress(done, total, line): a unit of work finished (uwbcli.cli.progress)
REPEAT_BUDGET_S = 5.0  # timing: a method stops repeating once its runs took this long (seconds)


@dataclass
class TruthInfo:
    """How the estimates were scored: ``kind`` trajectory | path | points, epochs matched, the gap allowed."""

    kind: TruthKind
    source: str | None
    matched: int
    epochs: int
    tolerance_s: float | None = None
    notes: list[str] = field(default_factory=list)


@dataclass
class MethodResult:
    """One method on one log: its figures (keys: :class:`Stat` values) and its track."""

    name: str
    family: str
    stats: dict[str, float]
    t: np.ndarray  # every epoch of the log, log order
    tags: list[str]
    xy: np.ndarray  # (n, 2), NaN where no fix
    status: list[str]
    errors: np.ndarray  # (matched,) horizontal errors of the matched epochs, NaN = no fix
    crlb: np.ndarray  # (matched,) per-epoch bound of the method's own model at the matched epochs
    bias: dict[str, np.ndarray] = field(default_factory=dict)  # "bias" or "bias_<anchor>" -> (n,)
    times_us: list[float] = field(default_factory=list)  # time per epoch of each repeat
    scored: np.ndarray | None = None  # (matched,) bool: the fixes the figures and the bound are over
    matched: np.ndarray | None = None  # (n,) bool: the epochs of t that ``errors`` are at
    crlb_model: str = ""  # which bound crlb is (uwbcli.bench.bounds.BoundModel.label)
    statuses: dict[str, int] = field(default_factory=dict)  # status -> matched epochs with it
    point_errors: dict[str, dict[str, Any]] = field(default_factory=dict)  # points truth: bench/points.py
    sigma_ratio: np.ndarray | None = None  # (matched,) the ok fixes' max(|ex|/sx, |ey|/sy), NaN elsewhere (stats.py)

    def stat(self, s: Stat | str) -> float:
        return self.stats[str(s)]


@dataclass
class BenchResult:
    """A whole bench: the log, how truth was matched, and each method's result (in the order run)."""

    log: str
    site: str
    truth: TruthInfo
    methods: list[MethodResult]
    anchors: np.ndarray  # (m, 2 or 3)
    anchor_ids: list[str]
    epochs: int
    tag_list: list[str]
    repeat: int
    range_sigma_m: float
    calibration: str | None = None
    tag_height: float | None = None
    truth_t: np.ndarray | None = None  # truth for the plots (trajectory kind): times, tags, xy
    truth_tags: list[str | None] | None = None
    truth_xy: np.ndarray | None = None
    path_xy: np.ndarray | None = None
    points_xy: dict[str, tuple[float, ...]] | None = None
    warnings: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    scoring: str = "ok"  # which fixes were scored: "ok" (status ok) or "all" (every fix)
    inputs: list[str] = field(default_factory=list)  # the files read (api.bench): a report is never written over one
    not_run: dict[str, str] = field(default_factory=dict)  # a method asked for that cannot run on the log -> why

    def ranked(self, key: Stat | str = Stat.RMSE) -> list[MethodResult]:
        """Methods sorted by ``key`` (ascending; methods without a value last)."""
        import math

        def order(m: MethodResult) -> tuple[int, float]:
            v = m.stats.get(str(key), float("nan"))
            return (1, 0.0) if v is None or math.isnan(v) else (0, v)

        return sorted(self.methods, key=order)

    def timed_runs(self) -> str:
        """How many timed runs the time medians are over: "3", or "1-3" when the time budget
        (:data:`REPEAT_BUDGET_S`) stopped a slow method early."""
        counts = sorted({len(m.times_us) for m in self.methods if m.times_us}) or [self.repeat]
        return str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"

    def method(self, name: str) -> MethodResult:
        for m in self.methods:
            if m.name == name:
                return m
        raise KeyError(name)


@dataclass
class MonteCarloResult:
    """Many simulated runs of the same scenario: per method and figure, the values of every run."""

    runs: int
    seeds: list[int]
    methods: list[str]
    values: dict[str, dict[str, list[float]]]  # method -> stat -> one value per run
    scenario: dict[str, Any] = field(default_factory=dict)
    repeat: int = 1
    warnings: list[str] = field(default_factory=list)
