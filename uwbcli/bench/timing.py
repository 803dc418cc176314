"""Timing a method on ranges already read, calibrated and reduced (no file I/O inside the clock).

Each method's batch run over every tag is timed ``repeat`` times (``time.perf_counter``); time per epoch =
(sum of the per-tag run times) / epochs, and the report gives the median over the repeats, in microseconds.
A method stops repeating once its runs have taken ``REPEAT_BUDGET_S`` seconds (the report's ``timing.runs``
per method says how many were made).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, cast

from uwbcli.bench.result import REPEAT_BUDGET_S

if TYPE_CHECKING:
    from uwbcli.algorithms.base import Tuning
    from uwbcli.localize import PreparedRanges

SMOOTH_SUFFIX = "+rts"  # a filter's smoothed row in a bench: "ckf-c+rts"
Family = Literal["model-free", "filter", "batch", "smoother"]  # a method's family; "smoother": a +rts row


@dataclass
class MethodTrack:
    """One method's output over the whole log (log order), and the time of each repeat (seconds)."""

    name: str
    family: Family
    columns: dict[str, Any]  # "x", "y", "status", bias columns, ...
    seconds: list[float] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what the method found (Track.notes): the report's warnings


def time_method(prepared: PreparedRanges, method: str, tuning: Tuning, repeat: int,
                smooth: bool = False) -> MethodTrack:
    """Run ``method`` on prepared ranges ``repeat`` times (a fresh estimator per tag each time), timing each
    whole run with ``perf_counter``; the last run's output is kept (the methods are deterministic).
    ``smooth``: the filter and its RTS pass, named ``<method>+rts``, family "smoother"."""
    import time

    from uwbcli.localize import method_class, run_method

    family = cast(Family, "smoother" if smooth else method_class(method).family)
    if family in ("filter", "smoother"):
        from uwbcli.algorithms.jit import compile_now

        compile_now()  # time the compiled kernels (numba installed), as a long localize runs them
    seconds = []
    track = None
    for _ in range(max(1, repeat)):
        start = time.perf_counter()
        track = run_method(prepared, method, tuning, smooth=smooth)
        seconds.append(time.perf_counter() - start)
        if sum(seconds) > REPEAT_BUDGET_S:  # a slow method (selfcal on a long log): its spread is small anyway
            break
    assert track is not None
    return MethodTrack(method + SMOOTH_SUFFIX if smooth else method, family, dict(track.data), seconds,
                       list(track.notes))


def bench_names(methods: Sequence[str], smooth: bool) -> list[str]:
    """The rows a bench gives: every method, each filter followed by its ``+rts`` row when ``smooth``."""
    from uwbcli.localize import can_smooth

    out = []
    for name in methods:
        out.append(name)
        if smooth and can_smooth(name):
            out.append(name + SMOOTH_SUFFIX)
    return out
