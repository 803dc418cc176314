"""The steps of :func:`~uwbcli.algorithms.selfcal.self_calibrate`: the checked input, pass 1 (the channels,
with the second-order bias correction) and pass 2 (the track). Each step appends what it finds wrong to
``warnings``; the verdict is :func:`uwbcli.algorithms.selfcal.result.verdict`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.geometry import MIN_RANGES
from uwbcli.algorithms.progress import Work
from uwbcli.algorithms.selfcal.covariance import channel_noise, position_covariance, propagate_noise
from uwbcli.algorithms.selfcal.options import (
    BIAS_DRAWS,
    CHANNEL_FIT_ACCEL_PSD,
    CHANNEL_PIN_SIGMA,
    CORR_MIN_SAMPLES,
    EXTENT_PERCENTILE,
    INIT_FIX_SIGMA,
    MIN_CHANNEL_RANGES,
    MIN_EXTENT_M,
    MIN_SOLVABLE_SHARE,
    MOTION_MOVING,
    MOTION_STATIC,
    MOTION_STRAIGHT,
    NOISE_DRAWS,
    PROGRESS_BIAS,
    PROGRESS_COVARIANCE,
    PROGRESS_FACTOR,
    PROGRESS_NOISE,
    PROGRESS_SMOOTH,
    PROGRESS_TRACK_FIT,
    STRAIGHT_MIN_WIDTH_M,
    STRAIGHT_MIN_WIDTH_SHARE,
    SelfCalOptions,
)
from uwbcli.algorithms.selfcal.problem import Problem, correlation_samples, initial_guess, smooth_states
from uwbcli.algorithms.selfcal.solver import FitOptions, NormalSolver, Solution, fit, round_iterations
from uwbcli.errors import UwbError


@dataclass
class Walk:
    """One tag's walk, checked: anchors with too few ranges are left out (``used`` False)."""

    t: np.ndarray  # (n,)
    ranges: np.ndarray  # (n, m_all), NaN = no range (and every range of an anchor left out)
    anchors_xy: np.ndarray  # (m_all, 2)
    dz: np.ndarray  # (n, m_all) anchor height minus the tag's height at each epoch
    ids: list[str]
    counts: np.ndarray  # (m_all,) ranges per anchor before leaving any out
    used: np.ndarray  # (m_all,) bool
    known_xy: np.ndarray | None  # (n, 2) surveyed positions (NaN elsewhere)
    warnings: list[str] = field(default_factory=list)

    @property
    def n_used(self) -> int:
        return int(self.used.sum())

    def problem(self, sigma: float, accel_psd: float, bias_prior_sigma: float, scale_prior_sigma: float,
                known_sigma_m: float) -> Problem:
        """The sparse problem over the used anchors."""
        return Problem(self.t, self.ranges[:, self.used], self.anchors_xy[self.used], self.dz[:, self.used], sigma,
                       accel_psd, bias_prior_sigma, scale_prior_sigma, self.known_xy, known_sigma_m)

    def full(self, values: np.ndarray, fill: float = np.nan, dtype: Any = float) -> np.ndarray:
        """Per used anchor -> per anchor of the log."""
        out = np.full(len(self.ids), fill, dtype=dtype)
        out[self.used] = values
        return out


def checked_walk(t: np.ndarray, ranges: np.ndarray, anchors_xy: np.ndarray, anchor_ids: list[str] | None,
                 anchor_dz: np.ndarray | None, known_xy: np.ndarray | None) -> Walk:
    """The input as arrays, checked (:class:`UwbError` for what cannot be solved), with its warnings."""
    t = np.asarray(t, dtype=float).ravel()
    ranges = np.array(ranges, dtype=float, ndmin=2)
    anchors_xy = np.asarray(anchors_xy, dtype=float)[:, :2]
    n, m_all = ranges.shape
    if len(t) != n:
        raise UwbError(f"{len(t)} times but {n} range rows")
    if anchors_xy.shape[0] != m_all:
        raise UwbError(f"{anchors_xy.shape[0]} anchors but {m_all} range columns")
    ids = list(anchor_ids) if anchor_ids is not None else [f"A{j}" for j in range(m_all)]
    dz = np.zeros(m_all) if anchor_dz is None else np.asarray(anchor_dz, dtype=float)
    if dz.shape not in ((m_all,), (n, m_all)) or not np.all(np.isfinite(dz)):
        raise UwbError(f"anchor_dz needs {m_all} finite heights (anchor minus tag), or one row of them per epoch "
                       f"({n}, {m_all}); got shape {dz.shape}")
    dz = np.broadcast_to(dz, (n, m_all)).copy()
    if known_xy is not None:
        known_xy = np.asarray(known_xy, dtype=float)
        if known_xy.shape != (n, 2):
            raise UwbError(f"known_xy needs one (x, y) row per epoch, shape ({n}, 2); got {known_xy.shape}")
    if n == 0:
        raise UwbError("selfcal needs a log with epochs; this one is empty")
    if not np.all(np.isfinite(t)):
        raise UwbError("selfcal: a time stamp is not a number")
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back):
        raise UwbError(f"selfcal needs epochs in time order; time goes backwards at epoch {int(back[0]) + 1}")
    ranges = np.where(ranges >= 0, ranges, np.nan)  # negative or NaN: no range
    counts = np.isfinite(ranges).sum(axis=0)
    if not counts.any():
        raise UwbError("selfcal: the log holds no range")
    used = counts >= MIN_CHANNEL_RANGES
    if not used.any():
        raise UwbError(f"selfcal needs at least {MIN_CHANNEL_RANGES} ranges to an anchor; this log has at most "
                       f"{int(counts.max())}")
    walk = Walk(t, np.where(used[None, :], ranges, np.nan), anchors_xy, dz, ids, counts, used, known_xy)
    for a, c in zip(ids, counts.tolist()):
        if 0 < c < MIN_CHANNEL_RANGES:
            walk.warnings.append(f"anchor {a}: only {c} range(s) (< {MIN_CHANNEL_RANGES}): its channel errors are "
                                 f"not estimated and its ranges are left out")
    solvable = int(np.count_nonzero(np.isfinite(walk.ranges).sum(axis=1) >= MIN_RANGES))
    if walk.n_used >= MIN_RANGES and solvable < MIN_SOLVABLE_SHARE * n:
        walk.warnings.append(f"only {solvable} of {n} epochs have ranges to {MIN_RANGES} or more anchors: the track "
                             f"between them rests on the motion prior and the channel errors are not observable")
    if walk.n_used < MIN_RANGES:
        walk.warnings.append(f"only {walk.n_used} anchor(s) have {MIN_CHANNEL_RANGES} or more ranges; selfcal needs "
                             f"at least {MIN_RANGES} to fix a 2D position, the track and the channel errors are not "
                             f"observable")
    return walk


@dataclass
class Start:
    """The start of pass 1 (per-epoch fixes and median biases, :func:`initial_guess`) and what the fixes say
    about the motion: ``motion`` is "moving", "straight" or "static" (:func:`motion_of`)."""

    p: np.ndarray  # (n, 2) fixes, gaps interpolated
    bias: np.ndarray  # (m',) median residual per used anchor
    good: np.ndarray  # (n,) epochs with an own fix
    motion: str
    length_m: float  # the fixes' spread along their main axis (5th-95th percentile)
    width_m: float  # ... and across it


def motion_of(p: np.ndarray, good: np.ndarray) -> tuple[str, float, float]:
    """How the tag moved, from its per-epoch fixes: the spread (5th to 95th percentile) of the fixes along
    their principal axes. "static": less than ``MIN_EXTENT_M`` along the main axis (a static tag cannot tell a
    channel bias from a position); "straight": across it less than ``STRAIGHT_MIN_WIDTH_M`` or
    ``STRAIGHT_MIN_WIDTH_SHARE`` of the length (the track's lateral offset and the biases trade); else
    "moving"."""
    q = p[good]
    if len(q) < 2:
        return MOTION_STATIC, 0.0, 0.0
    c = q - np.median(q, axis=0)
    _, _, vt = np.linalg.svd(c - c.mean(axis=0), full_matrices=False)
    proj = c @ vt.T
    lo, hi = np.percentile(proj, [EXTENT_PERCENTILE, 100.0 - EXTENT_PERCENTILE], axis=0)
    length, width = (float(v) for v in hi - lo)
    if length < MIN_EXTENT_M:
        return MOTION_STATIC, length, width
    if width < max(STRAIGHT_MIN_WIDTH_M, STRAIGHT_MIN_WIDTH_SHARE * length):
        return MOTION_STRAIGHT, length, width
    return MOTION_MOVING, length, width


def start_of(walk: Walk, tuning: Tuning) -> Start:
    used = walk.used
    p0, bias0, good0 = initial_guess(walk.t, walk.ranges[:, used], walk.anchors_xy[used], walk.dz[:, used], tuning)
    motion, length, width = motion_of(p0, good0)
    return Start(p0, bias0, good0, motion, length, width)


def hold_channels(prob: Problem, held: np.ndarray) -> None:
    """Pin the ``held`` channels (bool per used anchor) at 0 by priors of ``CHANNEL_PIN_SIGMA``."""
    h = np.concatenate([held, held])
    prob.prior_w = np.where(h, 1.0 / CHANNEL_PIN_SIGMA, prob.prior_w)
    prob.prior_mean = np.where(h, 0.0, prob.prior_mean)


@dataclass
class ChannelPass:
    """Pass 1: the channels under a loose motion prior, corrected for the estimator's own bias."""

    problem: Problem
    solution: Solution
    z: np.ndarray  # the solution minus the second-order bias
    tau: np.ndarray  # per used anchor: the residuals' correlation time in samples (1: white)
    covariance: np.ndarray | None  # (2 m', 2 m') biases then scales; None: could not be computed
    noise_m: np.ndarray  # per used anchor: the ranging noise 1-sigma
    correction: np.ndarray  # (2 m') what the bias correction added to [B, s]
    held: np.ndarray  # (m',) bool: channels held at 0 (not estimated: a static walk, or beyond the bounds)


def channel_steps(options: SelfCalOptions, fit_options: FitOptions) -> list[tuple[str, float]]:
    """Pass 1's steps and their weights (in LM iterations' time) for a progress plan."""
    bias = PROGRESS_BIAS * options.bias_draws / BIAS_DRAWS if options.bias_correction == "second-order" else 0.0
    return [("problem", PROGRESS_SMOOTH), ("LM", float(sum(round_iterations(fit_options)))),
            ("covariance", PROGRESS_FACTOR), ("noise draws", PROGRESS_NOISE), ("bias draws", bias)]


def track_steps(options: SelfCalOptions, fit_options: FitOptions) -> list[tuple[str, float]]:
    """Pass 2's steps and their weights, likewise."""
    return [("LM", PROGRESS_TRACK_FIT * sum(round_iterations(fit_options))),
            ("covariance", PROGRESS_COVARIANCE if options.covariance else 0.0)]


def fit_channels(walk: Walk, tuning: Tuning, options: SelfCalOptions, fit_options: FitOptions, start: Start,
                 held: np.ndarray | None = None, work: Work | None = None) -> ChannelPass:
    """Pass 1: q = max(accel_psd, ``CHANNEL_FIT_ACCEL_PSD``) (a prior stiffer than the walk cuts its turns and
    the channel errors absorb that); with ``correlated_noise`` each channel re-weighted by its correlation time
    and refitted; then the channel covariance, noise and second-order bias correction. ``held`` (bool per used
    anchor): channels pinned at 0 instead of estimated. ``work``: its progress (:func:`channel_steps`)."""
    work = (work or Work()).plan(*channel_steps(options, fit_options))
    work.part("problem")
    sigma = float(tuning.range_sigma_m)
    mu = walk.n_used
    held = np.zeros(mu, dtype=bool) if held is None else np.asarray(held, dtype=bool)
    prob = walk.problem(sigma, max(float(tuning.accel_psd), CHANNEL_FIT_ACCEL_PSD), options.bias_prior_sigma_m,
                        options.scale_prior_sigma, options.known_sigma_m)
    hold_channels(prob, held)
    states0 = smooth_states(prob.motion_band, start.p, start.good, INIT_FIX_SIGMA * sigma)
    sol = fit(prob, np.concatenate([states0.ravel(), np.where(held, 0.0, start.bias), np.zeros(mu)]), fit_options,
              work.part("LM"))
    tau = np.ones(mu)
    if options.correlated_noise:
        tau = correlation_samples(prob.jj, prob.range_residuals_m(sol.x), mu)
        tau = np.where(tau < CORR_MIN_SAMPLES, 1.0, tau)
        if np.any(tau > 1.0):
            prob.corr_w = 1.0 / np.sqrt(tau[prob.jj])
            sol = fit(prob, sol.x, fit_options, work.part("LM", f"{work.stage}: LM, correlated noise"))
    channels = ChannelPass(prob, sol, sol.x, tau, None, np.full(mu, np.nan), np.zeros(2 * mu), held)
    _correct_bias(channels, options, walk.warnings, work)
    if held.any():  # exactly 0, whatever the correction moved
        hh = np.concatenate([held, held])
        channels.z[prob.ns:] = np.where(hh, 0.0, channels.z[prob.ns:])
        channels.correction = np.where(hh, 0.0, channels.correction)
    return channels


def out_of_bounds(channels: ChannelPass, options: SelfCalOptions) -> np.ndarray:
    """Per used anchor, how far its estimate is beyond the integrity bounds: ``max(|B| / max_bias_m, |s| /
    max_scale_error)`` where that exceeds 1 (inf where not finite), else 0; held channels 0."""
    prob, mu = channels.problem, len(channels.tau)
    bias, scale = channels.z[prob.ns:prob.ns + mu], channels.z[prob.ns + mu:]
    limits = options.integrity
    excess = np.maximum(np.abs(bias) / limits.max_bias_m, np.abs(scale) / limits.max_scale_error)
    excess = np.where(np.isfinite(excess), excess, np.inf)
    return np.where((excess > 1.0) & ~channels.held, excess, 0.0)


def _correct_bias(channels: ChannelPass, options: SelfCalOptions, warnings: list[str], work: Work) -> None:
    """The channel covariance and noise at pass 1's solution, and the joint estimate's O(sigma^2) bias (one
    unknown position per epoch: the incidental-parameter effect, -0.17 m in B on the paper walk), measured by
    propagating noise draws through the solution's second-order expansion and subtracted."""
    prob, z, mu = channels.problem, channels.z, len(channels.tau)
    try:
        work.part("covariance")
        normal = NormalSolver.at(prob, z)  # factored once: covariance, noise, bias
        channels.covariance = normal.channel_covariance()
        noise = work.part("noise draws")
        if mu >= MIN_RANGES:
            channels.noise_m = channel_noise(prob, z, channels.tau, NOISE_DRAWS, options.seed, normal, noise)
        bias = work.part("bias draws")
        if options.bias_correction == "second-order" and options.bias_draws > 0 and mu >= MIN_RANGES:
            delta = propagate_noise(prob, z, np.nan_to_num(channels.noise_m), channels.tau, int(options.bias_draws),
                                    options.seed, True, normal, bias).bias
            channels.z = z - delta
            channels.correction = -np.asarray(delta)[prob.ns:]
    except (np.linalg.LinAlgError, RuntimeError) as err:  # singular: say so rather than fail
        warnings.append(f"the covariance could not be computed ({err}); the channel errors are not observable")



@dataclass
class TrackPass:
    """Pass 2: the track under the tuned motion prior, the channels held at pass 1's values."""

    problem: Problem
    solution: Solution
    sx: np.ndarray  # per epoch: position 1-sigma (NaN: not computed)
    sy: np.ndarray


def fit_track(walk: Walk, tuning: Tuning, options: SelfCalOptions, fit_options: FitOptions,
              channels: ChannelPass, work: Work | None = None) -> TrackPass:
    """Pass 2: q = ``tuning.accel_psd``, the channels pinned by tight priors around pass 1's estimates; the
    position sigmas add the channels' uncertainty (pass 1's channel covariance). ``work``: its progress
    (:func:`track_steps`)."""
    work = (work or Work()).plan(*track_steps(options, fit_options))
    track = walk.problem(float(tuning.range_sigma_m), float(tuning.accel_psd), CHANNEL_PIN_SIGMA, CHANNEL_PIN_SIGMA,
                         options.known_sigma_m)
    track.corr_w = channels.problem.corr_w
    track.prior_mean = channels.z[channels.problem.ns:].copy()
    sol = fit(track, channels.z, fit_options, work.part("LM"))
    work.part("covariance")
    n = len(walk.t)
    sx = np.full(n, np.nan)
    sy = np.full(n, np.nan)
    if options.covariance and channels.covariance is not None:
        try:
            pos = position_covariance(track, sol.x, channels.covariance)
            sx, sy = (np.sqrt(np.maximum(pos[:, i, i], 0.0)) for i in (0, 1))
        except (np.linalg.LinAlgError, RuntimeError) as err:
            walk.warnings.append(f"the track's covariance could not be computed ({err})")
    return TrackPass(track, sol, sx, sy)
