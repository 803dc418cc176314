"""A channel that went astray (its estimate beyond the integrity bounds): which of its ranges are faulted.

A fault over part of a log (an anchor moved, a cable swapped, a blocked spell: its ranges +2 m for 20 of 30 s)
drags that channel's estimate beyond the bounds; holding it at 0 then leaves every one of its ranges in the
track, the faulted ones metres off, and every row that has one failed its test. Instead (docs/selfcal.md,
"A channel astray over part of the log"): the track is fitted without the astray channels (:func:`leave_out`),
each astray channel's ranges are tested against that track (:func:`fitting_ranges`: a robust fit of its bias
and scale-factor error that starts at 0, i.e. inside the bounds), and those that do not fit are left out of
the log; the channel is then estimated again from the ranges that fit. A row whose range was left out is fixed
and tested on its other ranges; a range that cannot be tested (fewer than ``MIN_RANGES`` other ranges on its
row) is left out too.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from uwbcli.algorithms.geometry import MIN_RANGES
from uwbcli.algorithms.selfcal.options import MIN_CHANNEL_RANGES, REJECT_SIGMA, SCALE_PRIOR_SIGMA
from uwbcli.algorithms.selfcal.passes import Start, Walk
from uwbcli.algorithms.selfcal.problem import Problem
from uwbcli.model.median import median

FIT_ROUNDS = 8  # the robust fit's rounds (the inlier set settles in 3-4)
FIRST_GATE_SHARE = 0.5  # the first round's gate: this share of the bias bound (1 m of 2 m) around 0
MIN_SPELL_RANGES = MIN_CHANNEL_RANGES  # the ranges that do not fit come in spells at least this long on average
MAD_SIGMA = 1.4826  # median absolute deviation -> 1-sigma of a normal distribution


def leave_out(walk: Walk, start: Start, astray: np.ndarray) -> tuple[Walk, Start]:
    """The walk and start without the ``astray`` channels (bool per used anchor): the probe track."""
    used_idx = np.flatnonzero(walk.used)
    used = walk.used.copy()
    used[used_idx[astray]] = False
    probe = replace(walk, ranges=np.where(used[None, :], walk.ranges, np.nan), used=used, warnings=[])
    return probe, replace(start, bias=start.bias[~astray])


def rejected_share(prob: Problem, z: np.ndarray) -> np.ndarray:
    """Per used anchor: the share of its ranges whose residual at ``z`` is beyond ``REJECT_SIGMA`` sigmas."""
    far = np.abs(prob.range_residuals_m(z)) > REJECT_SIGMA * prob.sigma
    return np.bincount(prob.jj, far, prob.m) / np.maximum(np.bincount(prob.jj, None, prob.m), 1)


class Fitting(NamedTuple):
    """:func:`fitting_ranges`' answer, per epoch (n,): ``fits`` (the range fits the probe track), ``testable``
    (the row has a range to the anchor and at least ``MIN_RANGES`` ranges on the probe); ``other_bias_m``: the
    misfits' own bias when they too are a plausible channel level (within the bias bound, at least
    ``MIN_CHANNEL_RANGES`` of them: the channel changes level, the level nearer 0 is the one kept), else NaN."""

    fits: np.ndarray
    testable: np.ndarray
    other_bias_m: float = float("nan")


def _robust_fit(e: np.ndarray, d: np.ndarray, testable: np.ndarray, bias: float, gate: float,
                sigma: float) -> tuple[np.ndarray, float]:
    """The ranges (bool per epoch) that fit ``bias`` plus a scale-factor error within the Table-1 prior
    (``SCALE_PRIOR_SIGMA``: unbounded, the scale term absorbs a step) and the fitted bias, starting at ``bias``
    with ``gate``; no range when fewer than ``MIN_CHANNEL_RANGES`` fit."""
    scale = 0.0
    fits = np.zeros(len(e), dtype=bool)
    for _ in range(FIT_ROUNDS):
        with np.errstate(invalid="ignore"):
            now = testable & (np.abs(e - bias - scale * d) <= gate)
        if np.count_nonzero(now) < MIN_CHANNEL_RANGES:
            return np.zeros(len(e), dtype=bool), bias
        if np.array_equal(now, fits):
            break
        fits = now
        a = np.column_stack([np.ones(np.count_nonzero(fits)), d[fits]])
        if np.ptp(d[fits]) > 1.0:  # distances spread enough to tell the scale from the bias
            scale = float(np.clip(np.linalg.lstsq(a, e[fits], rcond=None)[0][1], -SCALE_PRIOR_SIGMA,
                                  SCALE_PRIOR_SIGMA))
            bias = float(np.mean(e[fits] - scale * d[fits]))  # the least-squares bias at that scale
        else:
            bias, scale = median(e[fits]), 0.0
        left = e[fits] - bias - scale * d[fits]
        gate = REJECT_SIGMA * max(MAD_SIGMA * median(np.abs(left - median(left))), sigma)
    return fits, bias


def fitting_ranges(walk: Walk, probe: Walk, states: np.ndarray, anchor: int, sigma: float,
                   max_bias_m: float) -> Fitting:
    """Which of ``anchor``'s ranges (index in the log) fit the probe track ``states`` (n, 2) with the channel's
    bias and scale-factor error (within the Table-1 prior) fitted robustly to the ranges near the model: the
    first round keeps ranges within ``FIRST_GATE_SHARE * max_bias_m`` of the distance, later rounds those
    within ``REJECT_SIGMA`` robust sigmas (at least ``sigma``) of the fit. The misfits are then fitted on their
    own: when they too are a plausible level (:class:`Fitting`) nearer 0, they are the ones kept (a fault over
    most of the log leaves the good ranges the minority). ``fits`` is all False when fewer than
    ``MIN_CHANNEL_RANGES`` ranges fit, or when those that do not fit are scattered over the log (spells of fewer
    than ``MIN_SPELL_RANGES`` tested ranges on average: an anchor NLOS-ridden throughout, whose fitting ranges
    would be a chance slice of its excess, not a fault over part of the log)."""
    r = walk.ranges[:, anchor]
    testable = np.isfinite(r) & (np.isfinite(probe.ranges).sum(axis=1) >= MIN_RANGES)
    d = np.sqrt(np.sum((states - walk.anchors_xy[anchor]) ** 2, axis=1) + walk.dz[:, anchor] ** 2)
    e = np.where(testable, r - d, np.nan)
    none = Fitting(np.zeros(len(r), dtype=bool), testable)
    fits, bias = _robust_fit(e, d, testable, 0.0, FIRST_GATE_SHARE * max_bias_m, sigma)
    rest = testable & ~fits
    other = float("nan")
    if fits.any() and np.count_nonzero(rest) >= MIN_CHANNEL_RANGES:
        level = median(e[rest])
        spread = MAD_SIGMA * median(np.abs(e[rest] - level))
        theirs, other = _robust_fit(e, d, rest, level, REJECT_SIGMA * max(spread, sigma), sigma)
        if not theirs.any() or abs(other) > max_bias_m:
            other = float("nan")
        elif abs(other) < abs(bias):  # the misfits are the level nearer 0: they are the channel, the rest faulted
            fits, other = _robust_fit(e, d, testable, other, REJECT_SIGMA * max(spread, sigma), sigma)[0], bias
    out = testable[testable] & ~fits[testable]  # in time order, over the tested ranges
    spells = np.count_nonzero(out[1:] & ~out[:-1]) + int(out[0]) if len(out) else 0
    if not fits.any() or spells and np.count_nonzero(out) / spells < MIN_SPELL_RANGES:  # scattered: no spell
        return none
    return Fitting(fits, testable, other)
