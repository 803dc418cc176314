"""The joint survey of a walk: anchors, the tag's track and every channel's scale and bias (Eq. 2) in one
sparse least-squares problem (:class:`~uwbcli.algorithms.survey.problem.SurveyProblem`), solved by selfcal's
Levenberg-Marquardt (:func:`~uwbcli.algorithms.selfcal.solver.fit`, Huber IRLS) and its banded/Schur normal
solver for the covariance.

The start (:func:`start_anchors`): anchors without a start position (no anchor-anchor ranges) are found from
a first track: per-epoch ILS fixes on the anchors that have one (>= 3, not collinear; selfcal's
:func:`~uwbcli.algorithms.selfcal.problem.initial_guess`), then each missing anchor by least squares of
``h_k = |p_k - a| + B`` (horizontal ranges, B its bias) over those fixes, from a grid of starts around the
track (the cost has local minima mirrored across the track).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.progress import Work
from uwbcli.algorithms.selfcal.options import (
    BIAS_PRIOR_SIGMA_M,
    CHANNEL_FIT_ACCEL_PSD,
    CORR_MIN_SAMPLES,
    SCALE_PRIOR_SIGMA,
)
from uwbcli.algorithms.selfcal.problem import correlation_samples, initial_guess, smooth_states
from uwbcli.algorithms.selfcal.solver import FitOptions, NormalSolver, fit, round_iterations
from uwbcli.algorithms.survey.bias import second_order_bias
from uwbcli.algorithms.survey.mds import PairStats
from uwbcli.algorithms.survey.problem import SurveyProblem

START_GRID = 7  # starts per axis for a missing anchor
START_MARGIN_M = 4.0  # the grid spans the track's box widened by this
START_FIXES = 600  # fixes used per missing anchor's start (evenly spaced)
START_ROUNDS = 3  # track -> missing anchors, then again with every anchor
START_BIAS_SIGMA_M = 0.5  # the start's prior on a located anchor's bias
# progress (uwbcli.algorithms.progress): each step's time in LM iterations of the joint fit (CPU time, measured
# on 10 min and 1 h walks of 6 anchors, docs/survey.md)
PROGRESS_TRACK = 10.0  # one first track (initial_guess) over the anchors with a start (7-13)
# one missing anchor located from that track (START_GRID^2 small fits on START_FIXES fixes): as long as an LM
# iteration over this many ranges (2 iterations of a 10 min walk of 6 anchors, 0.4 of a 1 h one)
PROGRESS_LOCATE_RANGES = 80000.0
PROGRESS_BIAS = 7.0  # the second-order bias: the channels' noise and the bias draws (4-11)
PROGRESS_COVARIANCE = 0.2  # the correlation times and the normal matrix at the solution
JOINT_FIT = FitOptions(loss="huber", k=1.5, solver="lm", max_nfev=100)  # the joint fit (max_nfev: an argument)


@dataclass
class WalkData:
    """Stacked walks: times (monotone; segments offset), ranges per channel, the channels' anchors, heights of
    each channel's anchor above the tag, known positions (NaN rows: unknown) and the segment breaks."""

    t: np.ndarray
    ranges: np.ndarray  # (n, C)
    ch_anchor: np.ndarray  # (C,)
    dz: np.ndarray  # (C,)
    known_xy: np.ndarray  # (n, 2)
    breaks: np.ndarray  # epoch k whose step to k + 1 crosses a segment boundary


@dataclass
class JointResult:
    anchors_xy: np.ndarray
    cov: np.ndarray  # (A, 2, 2)
    bias: np.ndarray  # (C,)
    scale: np.ndarray  # (C,)
    bias_sigma: np.ndarray
    scale_sigma: np.ndarray
    pair_bias: float
    track: np.ndarray  # (n, 4)
    residual_rms_m: float
    converged: bool
    message: str
    warnings: list[str] = field(default_factory=list)


def locate_anchor(p: np.ndarray, h: np.ndarray, sigma: float = 0.1) -> tuple[np.ndarray, float, float]:
    """Anchor (2,) and bias from fixes p (n, 2) and horizontal ranges h (n,): multi-start least squares of
    ``|p - a| + B - h`` with a prior ``B ~ N(0, START_BIAS_SIGMA_M^2)`` weighted as much as all the ranges
    (``sqrt(n) sigma B / START_BIAS_SIGMA_M``): along the valley where moving the anchor towards the track
    trades with a larger bias, the start takes the small-bias end (a walk that passes near an anchor otherwise
    started it 1.4 m off, bias 1.4 m, and the joint fit stayed there). Returns the best start's solution and its
    RMS range residual."""
    from scipy.optimize import least_squares

    lo, hi = p.min(axis=0) - START_MARGIN_M, p.max(axis=0) + START_MARGIN_M
    best = (np.full(2, np.nan), 0.0, np.inf)
    prior_w = np.sqrt(len(h)) * sigma / START_BIAS_SIGMA_M

    def fun(x: np.ndarray) -> np.ndarray:
        return np.append(np.hypot(p[:, 0] - x[0], p[:, 1] - x[1]) + x[2] - h, prior_w * x[2])

    for gx in np.linspace(lo[0], hi[0], START_GRID):
        for gy in np.linspace(lo[1], hi[1], START_GRID):
            sol = least_squares(fun, np.array([gx, gy, 0.0]), method="lm", max_nfev=200)
            cost = float(np.sum(sol.fun ** 2))
            if cost < best[2]:
                best = (sol.x[:2].copy(), float(sol.x[2]), cost)
    return best[0], best[1], float(np.sqrt(np.mean((fun(np.append(best[0], best[1]))[:-1]) ** 2)))


def start_weights(data: WalkData, has_start: np.ndarray, rounds: int = START_ROUNDS) -> list[float]:
    """:func:`start_anchors`'s rounds' weights in a progress plan (LM iterations of the joint fit): a track
    over the channels of anchors with a start (round 1: those given; then all), and for each missing anchor
    a location whose cost does not grow with the walk (``START_FIXES`` fixes)."""
    missing = int(np.count_nonzero(~has_start))
    started = float(np.mean(has_start[data.ch_anchor])) if len(data.ch_anchor) else 1.0
    return [PROGRESS_TRACK * (started if r == 0 else 1.0) + _locate_weight(data) * missing for r in range(rounds)]


def _locate_weight(data: WalkData) -> float:
    return PROGRESS_LOCATE_RANGES / max(int(np.isfinite(data.ranges).sum()), 1)


def start_anchors(data: WalkData, anchors_xy: np.ndarray, has_start: np.ndarray, tuning: Tuning,
                  rounds: int = START_ROUNDS, work: Work | None = None) -> np.ndarray:
    """Start positions for anchors without one (``has_start`` False), from a track on the others; then
    ``rounds - 1`` more rounds with the track on every anchor (redundant ranges: the biases are seen).
    ``work``: told after each track and each anchor located."""
    out = anchors_xy.copy()
    known = has_start.copy()
    weights = start_weights(data, has_start, rounds)
    missing = np.flatnonzero(~has_start)
    locate = _locate_weight(data)
    parts = (work or Work()).split(weights, [f"round {r + 1}" for r in range(rounds)])
    for part, share in zip(parts, weights):
        use = np.flatnonzero(known[data.ch_anchor])
        if len(np.unique(data.ch_anchor[use])) < 3:
            return out
        fixes, _, good = initial_guess(data.t, data.ranges[:, use], out[data.ch_anchor[use]], data.dz[use],
                                       tuning)
        part.at(1.0 - locate * len(missing) / share)
        for located, a in enumerate(missing):
            cols = np.flatnonzero(data.ch_anchor == a)
            pts, hs = [], []
            for c in cols:
                ok = good & np.isfinite(data.ranges[:, c])
                pts.append(fixes[ok])
                hs.append(np.sqrt(np.maximum(data.ranges[ok, c] ** 2 - data.dz[c] ** 2, 0.0)))
            p, h = np.concatenate(pts), np.concatenate(hs)
            if len(h) < 3:
                continue
            step = max(1, len(h) // START_FIXES)
            out[a] = locate_anchor(p[::step], h[::step], tuning.range_sigma_m)[0]
            known[a] = bool(np.isfinite(out[a]).all())
            part.at(1.0 - locate * (len(missing) - located - 1) / share)
    return out


def joint_steps(bias_correction: bool = True) -> list[tuple[str, float]]:
    """:func:`solve_joint`'s steps and their weights (LM iterations) for a progress plan."""
    return [("track", PROGRESS_TRACK), ("LM", float(sum(round_iterations(JOINT_FIT)))),
            ("bias draws", PROGRESS_BIAS if bias_correction else 0.0), ("covariance", PROGRESS_COVARIANCE)]


def solve_joint(data: WalkData, anchors_xy: np.ndarray, free: np.ndarray, tuning: Tuning,
                pairs: PairStats | None = None, anchor_dz2: np.ndarray | None = None, pair_bias0: float = 0.0,
                fit_pair_bias: bool = False, max_nfev: int = 100,
                scale_prior_sigma: float = SCALE_PRIOR_SIGMA, bias_correction: bool = True,
                correlated: bool = True, work: Work | None = None) -> JointResult:
    """One joint fit from ``anchors_xy`` (every anchor with a start); ``free`` (A, 2) the coordinates estimated.
    ``work``: its progress (:func:`joint_steps`)."""
    sigma = tuning.range_sigma_m
    accel = max(tuning.accel_psd, CHANNEL_FIT_ACCEL_PSD)
    prob = SurveyProblem(data.t, data.ranges, data.ch_anchor, anchors_xy, free, data.dz, sigma, accel,
                         BIAS_PRIOR_SIGMA_M, scale_prior_sigma, data.known_xy, data.breaks, pairs, anchor_dz2,
                         fit_pair_bias)
    prob.pair_bias0 = pair_bias0
    opts = replace(JOINT_FIT, max_nfev=max_nfev)
    work = (work or Work()).plan(*joint_steps(bias_correction))
    work.part("track")
    p, bias, good = initial_guess(data.t, data.ranges, anchors_xy[data.ch_anchor], data.dz, tuning)
    states = smooth_states(prob.motion, p, good, 1.5 * sigma)
    C = len(data.ch_anchor)
    z0 = np.concatenate([states.ravel(), bias, np.zeros(C), anchors_xy.ravel()[prob.free_cols],
                         [pair_bias0] if prob.fit_pair_bias else []])
    sol = fit(prob, z0, opts, work.part("LM"))
    z = sol.x
    bias_work = work.part("bias draws")
    J = prob.jacobian(z)
    ns = NormalSolver(prob, (J.T @ J).tocsr())
    if bias_correction:
        z = z - second_order_bias(prob, z, solver=ns, work=bias_work)
    work.part("covariance")
    tau = correlation_samples(prob.jj, prob.range_residuals_m(z), prob.m)
    if correlated and float(tau.max()) >= CORR_MIN_SAMPLES:
        # dense logs (LIAS, 100 Hz: tau ~ 100 samples): the covariance counts each channel's ranges as 1 / tau
        # independent ones; the estimate keeps the white weights (refitting with 1 / tau let the motion prior
        # pull the track, and the anchors, off: 0.23 m RMS instead of 0.13 m on the LIAS clip)
        prob.corr_w = 1.0 / np.sqrt(np.where(tau >= CORR_MIN_SAMPLES, tau, 1.0))[prob.jj]
        J = prob.jacobian(z)
        ns = NormalSolver(prob, (J.T @ J).tocsr())
    warnings: list[str] = []
    try:
        border = ns.channel_covariance()
    except np.linalg.LinAlgError:
        border = np.full((prob.nx - prob.ns,) * 2, np.nan)
        warnings.append("the joint problem is singular at its solution: some anchor coordinate is not observable")
    nb = 2 * C
    full = np.zeros((free.size, free.size))
    f = prob.free_cols
    full[np.ix_(f, f)] = border[nb:nb + len(f), nb:nb + len(f)]
    A = len(anchors_xy)
    cov = np.stack([full[2 * k:2 * k + 2, 2 * k:2 * k + 2] for k in range(A)])
    res = prob.range_residuals_m(z)
    sd = np.sqrt(np.maximum(np.diag(border), 0.0))
    return JointResult(prob.anchor_positions(z), cov, z[prob.ns:prob.ns + C], z[prob.ns + C:prob.ns + 2 * C],
                       sd[:C], sd[C:2 * C], prob.pair_bias(z), z[:prob.ns].reshape(-1, 4),
                       float(np.sqrt(np.mean(res ** 2))) if len(res) else float("nan"), sol.status > 0,
                       sol.message, warnings)
