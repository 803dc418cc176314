"""selfcal's result and its verdict: per-anchor statistics, statuses and the observability warnings."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uwbcli.algorithms.base import STATUS_NO_CONVERGENCE, STATUS_OK, STATUS_PREDICTED
from uwbcli.algorithms.geometry import MIN_RANGES, nearly_in_a_line
from uwbcli.algorithms.integrity import STATUS_SUSPECT, consistent, plausible, site_box
from uwbcli.algorithms.robust import Loss
from uwbcli.algorithms.selfcal.options import (
    BIAS_STD_WARN_M,
    KNOWN_DISAGREE_SIGMAS,
    MAX_PLAUSIBLE_SCALE,
    MAX_POSITION_SIGMA_M,
    MIN_DISTANCE_SPREAD_M,
    MIN_DURATION_S,
    MIN_EXTENT_M,
    MOTION_MOVING,
    MOTION_STATIC,
    NEIGHBOUR_FAIL_SHARE,
    NEIGHBOUR_WINDOW_S,
    REJECT_SIGMA,
    REJECTED_SHARE_WARN,
    SCALE_STD_WARN,
    SelfCalOptions,
)
from uwbcli.algorithms.selfcal.passes import ChannelPass, TrackPass, Walk
from uwbcli.algorithms.selfcal.problem import Problem
from uwbcli.model.median import median


@dataclass
class SelfCalResult:
    """The batch solution: per-epoch track, per-anchor channel errors with 1-sigma, solver diagnostics."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    sx: np.ndarray
    sy: np.ndarray
    anchor_ids: list[str]
    bias_m: np.ndarray  # per anchor (NaN: anchor without ranges)
    bias_std_m: np.ndarray
    scale_factor_error: np.ndarray
    scale_factor_error_std: np.ndarray
    noise_m: np.ndarray  # per anchor: the ranging noise 1-sigma (robust; corrected for what the fit absorbs)
    correlation_samples: np.ndarray  # per anchor: the residuals' correlation time in samples (1: white)
    before: np.ndarray  # (m, 2) per anchor: mean, std of measured - distance from the track (NaN: no ranges)
    after: np.ndarray  # (m, 2) the same after Eq. 5 with the estimated errors
    ranges_used: np.ndarray  # per anchor: how many ranges entered the fit (a faulted spell left out: not counted)
    downweighted: np.ndarray  # per anchor: ranges the robust loss down-weighted (|z| beyond its corner)
    rejected: np.ndarray  # per anchor: ranges whose final residual exceeds REJECT_SIGMA sigmas
    status: list[str]  # per epoch
    cost: float
    iterations: int  # Jacobian evaluations of the solver
    function_evaluations: int
    converged: bool
    solver_message: str
    residual_rms_m: float  # RMS of the range residuals (m) at the solution
    noise_scale: float  # sqrt(chi-square per dof): measured noise / assumed (tuning.range_sigma_m)
    bias_correction: np.ndarray  # (2 m') what the second-order bias correction added to [B, s] of used anchors
    loss: Loss
    seconds: float
    warnings: list[str] = field(default_factory=list)
    channel_covariance: np.ndarray | None = None  # (2 m', 2 m') over used anchors: biases then scales
    motion: str = MOTION_MOVING  # what the fixes say: "moving", "straight" or "static" (passes.motion_of)
    held: list[str] = field(default_factory=list)  # anchors whose channel errors were held at 0, not estimated
    suspect: int = 0  # rows that failed their integrity test (status "suspect")

    @property
    def observable(self) -> bool:
        """The verdict in one word: the channels were estimated (none held) and no warning was raised."""
        return not self.held and not self.warnings


def verdict(walk: Walk, channels: ChannelPass, track: TrackPass, options: SelfCalOptions, sigma: float,
            seconds: float, motion: str = MOTION_MOVING, astray: np.ndarray | None = None) -> SelfCalResult:
    """The result of both passes: the channels exactly at pass 1's values, the track of pass 2, per-anchor
    statistics against the track, statuses, and the warnings (``walk.warnings`` grows by the verdict's).

    A row with a fix is ``ok`` only if it passes its integrity test (:func:`row_integrity`), else ``suspect``;
    channels held at 0 (``channels.held``) are reported as NaN (not estimated). ``astray`` (bool per used
    anchor): channels held because their estimate went beyond the bounds; a row with a range to one of them
    fails its test (the anchor's ranges do not fit the model)."""
    prob, z = track.problem, track.solution.x
    mu = walk.n_used
    states = prob.split(z)[0]
    bias_u, scale_u = prob.prior_mean[:mu], prob.prior_mean[mu:]  # exactly the pass-1 values
    cov_c = channels.covariance
    std_c = np.sqrt(np.diag(cov_c)) if cov_c is not None else np.full(2 * mu, np.nan)
    bias_std_u, scale_std_u = std_c[:mu], std_c[mu:]
    # noise scale: chi-square per degree of freedom of the whole (whitened) track problem
    chi2 = float(np.sum(prob.residuals(z) ** 2))
    noise_scale = math.sqrt(chi2 / max(prob.nrows - prob.nx, 1))
    zw = prob.range_residuals_m(z) / sigma
    down_u = np.bincount(prob.jj, (np.abs(zw) > options.loss_k) & (options.loss != "linear"), mu).astype(int)
    rej_u = np.bincount(prob.jj, np.abs(zw) > REJECT_SIGMA, mu).astype(int)
    _, _, dist, _, _ = prob.geometry(z)
    solutions = [channels.solution, track.solution]
    converged = all(s.status > 0 for s in solutions)
    walk.warnings.extend(_observability_warnings(walk, prob, z, dist, zw, sigma, bias_std_u, scale_std_u, scale_u,
                                                 rej_u, motion == MOTION_STATIC))
    if not converged:
        walk.warnings.append(f"the solver stopped before converging ({'; '.join(s.message for s in solutions)})")
    has_fix = np.isfinite(walk.ranges).sum(axis=1) >= MIN_RANGES
    held = channels.held
    astray = np.zeros(mu, dtype=bool) if astray is None else astray
    passed, failures = row_integrity(walk, prob, z, sigma, options, track.sx, track.sy, astray)
    status = [STATUS_NO_CONVERGENCE if not converged else (STATUS_OK if p else STATUS_SUSPECT) if h
              else STATUS_PREDICTED for h, p in zip(has_fix.tolist(), passed.tolist())]
    suspect = int(np.count_nonzero(has_fix & ~passed)) if converged else 0
    if suspect:
        why = ", ".join(f"{c} {name}" for name, c in failures.items() if c)
        walk.warnings.append(f"{suspect} of {int(has_fix.sum())} rows with a fix failed their integrity test and are "
                             f"{STATUS_SUSPECT} ({why})")
    bias_out, scale_out = np.where(held, np.nan, bias_u), np.where(held, np.nan, scale_u)
    bias_std_u, scale_std_u = np.where(held, np.nan, bias_std_u), np.where(held, np.nan, scale_std_u)
    rr = zw * sigma
    # the walk's before/after statistics: measured - distance from the estimated track, raw and after Eq. 5
    raw = prob.r - dist
    after = (prob.r - bias_u[prob.jj]) / (1.0 + scale_u[prob.jj]) - dist
    before_u, after_u = (np.array([[np.mean(e[prob.jj == j]), np.std(e[prob.jj == j], ddof=1)]
                                   if np.count_nonzero(prob.jj == j) > 1 else [np.nan, np.nan] for j in range(mu)])
                         for e in (raw, after))
    m_all = len(walk.ids)
    before_all = np.full((m_all, 2), np.nan)
    after_all = np.full((m_all, 2), np.nan)
    before_all[walk.used], after_all[walk.used] = before_u, after_u
    full = walk.full
    return SelfCalResult(
        t=walk.t, x=states[:, 0].copy(), y=states[:, 1].copy(), vx=states[:, 2].copy(), vy=states[:, 3].copy(),
        sx=track.sx, sy=track.sy, anchor_ids=walk.ids, bias_m=full(bias_out), bias_std_m=full(bias_std_u),
        scale_factor_error=full(scale_out), scale_factor_error_std=full(scale_std_u), noise_m=full(channels.noise_m),
        correlation_samples=full(channels.tau), before=before_all, after=after_all,
        ranges_used=ranges_in_fit(walk), downweighted=full(down_u, 0, int), rejected=full(rej_u, 0, int),
        status=status, cost=float(track.solution.cost),
        iterations=sum(s.njev for s in solutions), function_evaluations=sum(s.nfev for s in solutions),
        converged=converged, solver_message="; ".join(s.message for s in solutions),
        residual_rms_m=float(np.sqrt(np.mean(rr ** 2))) if len(rr) else float("nan"), loss=options.loss,
        noise_scale=noise_scale, bias_correction=channels.correction,
        seconds=seconds, warnings=walk.warnings, channel_covariance=cov_c, motion=motion,
        held=[a for a, h in zip([a for a, u in zip(walk.ids, walk.used) if u], held.tolist()) if h], suspect=suspect)


def ranges_in_fit(walk: Walk) -> np.ndarray:
    """Per anchor: its ranges in the fit (a faulted spell left out is not), or for an anchor left out, its
    ranges in the log."""
    return np.where(walk.used, np.isfinite(walk.ranges).sum(axis=0), walk.counts).astype(int)


def row_integrity(walk: Walk, prob: Problem, z: np.ndarray, sigma: float, options: SelfCalOptions, sx: np.ndarray,
                  sy: np.ndarray, astray: np.ndarray) -> tuple[np.ndarray, dict[str, int]]:
    """Per epoch (n,): True where the row passes its integrity test, and how many rows failed each part.

    * consistency: the row's post-fit range residuals (every range it has, against the track and the channel
      estimates) by :func:`uwbcli.algorithms.integrity.consistent` with 2 unknowns (x, y);
    * plausibility: the position within the anchors' box grown by the margin, every channel estimate within
      the bounds (:func:`uwbcli.algorithms.integrity.plausible`);
    * precision: the position 1-sigma (``hypot(sx, sy)``, the channels' uncertainty included) at most
      ``MAX_POSITION_SIGMA_M`` (a weakly observable walk leaves the track free to slide with the biases);
    * no range to an anchor whose channel went astray (``astray``: held at 0 because its estimate was beyond
      the bounds; with 3 anchors one such range can pull a fix metres off and still leave consistent residuals);
    * a row of at most ``MIN_RANGES`` ranges (one spare range or none: 3 anchors, where a faulted spell cannot
      be left out, or a row of a larger site missing the others' ranges), its neighbours: most rows around it
      passed the tests above (:func:`neighbours_pass`). Four anchors, A3 present in 1 row of 20 and A2 NLOS by
      3-6 m for 20 s: the 3-range rows amid the spell were `ok` 7.5 m off while the rule applied on 3 anchors
      only.
    """
    limits = options.integrity
    n, mu = prob.n, prob.m
    res = np.full((n, mu), np.nan)
    res[prob.kk, prob.jj] = prob.range_residuals_m(z)
    ok_ranges = consistent(res, np.isfinite(res), 2, sigma, limits)
    states, bias, scale = prob.split(z)
    box = site_box(walk.anchors_xy, limits)
    ok_place = plausible(states[:, 0], states[:, 1], box, limits, np.broadcast_to(bias, (n, mu)),
                         np.broadcast_to(scale, (n, mu)))
    with np.errstate(invalid="ignore"):
        ok_sigma = np.hypot(sx, sy) <= MAX_POSITION_SIGMA_M  # no covariance (NaN): the precision is not known
    ok_anchor = ~(np.isfinite(res) & astray[None, :]).any(axis=1)
    ok_side = np.full(n, not nearly_in_a_line(prob.anchors))
    own = ok_ranges & ok_place & ok_sigma & ok_anchor & ok_side
    n_ranges = np.isfinite(res).sum(axis=1)
    # a row of MIN_RANGES ranges or fewer (at most one spare) is judged by its neighbours too, whatever the site's
    # anchor count; a row with more has spare ranges of its own to show a fault and is exempt
    ok_around = neighbours_pass(walk.t, own, n_ranges >= MIN_RANGES) | (n_ranges > MIN_RANGES)
    failures = {"inconsistent ranges": int(np.count_nonzero(~ok_ranges)),
                "off the site or implausible channels": int(np.count_nonzero(~ok_place)),
                f"position 1-sigma above {MAX_POSITION_SIGMA_M:g} m": int(np.count_nonzero(~ok_sigma)),
                "a range to an anchor whose channel went astray": int(np.count_nonzero(~ok_anchor)),
                "the anchors are nearly in a line: which side of it the tag is, cannot be told":
                    int(np.count_nonzero(~ok_side)),
                f"most rows within {NEIGHBOUR_WINDOW_S:g} s failed": int(np.count_nonzero(own & ~ok_around))}
    return own & ok_around, failures


def neighbours_pass(t: np.ndarray, own: np.ndarray, has_fix: np.ndarray) -> np.ndarray:
    """Per epoch: True where at most ``NEIGHBOUR_FAIL_SHARE`` of the rows with a fix within
    ``NEIGHBOUR_WINDOW_S`` seconds (itself included) failed their own test (``own`` False). A smoothed track's
    fix rests on its neighbours' ranges through the motion prior: amid a spell of failed rows a row whose own
    residuals look consistent is one where the fit moved the fault onto another channel (3 anchors, A1 +3-6 m
    for 20 s: `ok` rows 3.4 m off), not one the ranges vouch for."""
    fail = np.concatenate([[0], np.cumsum(has_fix & ~own)])
    rows = np.concatenate([[0], np.cumsum(has_fix)])
    lo = np.searchsorted(t, t - NEIGHBOUR_WINDOW_S, side="left")
    hi = np.searchsorted(t, t + NEIGHBOUR_WINDOW_S, side="right")
    return (fail[hi] - fail[lo]) <= NEIGHBOUR_FAIL_SHARE * np.maximum(rows[hi] - rows[lo], 1)


def _observability_warnings(walk: Walk, prob: Problem, z: np.ndarray, dist: np.ndarray, zw: np.ndarray, sigma: float,
                            bias_std_u: np.ndarray, scale_std_u: np.ndarray, scale_u: np.ndarray,
                            rej_u: np.ndarray, static: bool = False) -> list[str]:
    """What the solution says about the data: too short or too static a walk, channels whose distances hardly
    vary, weakly observable or NLOS-ridden channels, a fit gone astray, surveyed points their ranges miss,
    anchors without a range."""
    warnings = []
    t, ids, used = walk.t, walk.ids, walk.used
    counts = ranges_in_fit(walk)
    n, mu = len(t), walk.n_used
    states = prob.split(z)[0]
    duration = float(t[-1] - t[0])
    if duration < MIN_DURATION_S:
        warnings.append(f"the walk lasts {duration:.2f} s (< {MIN_DURATION_S:.0f} s): too short to separate the "
                        f"channel biases and scale-factor errors from the track")
    extent = float(math.hypot(np.ptp(states[:, 0]), np.ptp(states[:, 1])))
    if extent < MIN_EXTENT_M and not static:  # static: said once, by the start (channels held)
        warnings.append(f"the path spans {extent:.2f} m (< {MIN_EXTENT_M:.0f} m): too little motion to observe "
                        f"the channel errors (a static tag cannot tell a bias from a position)")
    dmin = np.full(mu, np.inf)
    dmax = np.full(mu, -np.inf)
    np.minimum.at(dmin, prob.jj, dist)
    np.maximum.at(dmax, prob.jj, dist)
    used_ids = [a for a, u in zip(ids, used) if u]
    weak: list[int] = []
    for j, a in enumerate(used_ids):
        if static:  # the channels are held at 0: nothing to say about their observability
            break
        spread = dmax[j] - dmin[j]
        if spread < MIN_DISTANCE_SPREAD_M:
            warnings.append(f"anchor {a}: its distances span only {spread:.2f} m (< {MIN_DISTANCE_SPREAD_M:.0f} m): "
                            f"its scale-factor error and bias are not separable")
        if np.isfinite(bias_std_u[j]) and (bias_std_u[j] > BIAS_STD_WARN_M or scale_std_u[j] > SCALE_STD_WARN):
            weak.append(j)
        share = rej_u[j] / max(counts[used][j], 1)
        if share > REJECTED_SHARE_WARN:
            warnings.append(f"anchor {a}: {rej_u[j]} of {counts[used][j]} ranges ({100 * share:.0f} %) are beyond "
                            f"{REJECT_SIGMA:.0f} sigma of the model (NLOS? wrong site?)")
    if len(weak) == 1:
        j = weak[0]
        warnings.append(f"anchor {used_ids[j]}: weakly observable: bias 1-sigma {bias_std_u[j]:.3f} m, scale-factor "
                        f"error 1-sigma {scale_std_u[j]:.4f} (thresholds {BIAS_STD_WARN_M} m, {SCALE_STD_WARN}); walk "
                        f"longer, over more of the area")
    elif weak:  # one line for all of them (a short walk: every anchor)
        jb, js = max(weak, key=lambda j: bias_std_u[j]), max(weak, key=lambda j: scale_std_u[j])
        warnings.append(f"anchors {', '.join(used_ids[j] for j in weak)}: weakly observable: bias 1-sigma up to "
                        f"{bias_std_u[jb]:.3f} m ({used_ids[jb]}), scale-factor error 1-sigma up to "
                        f"{scale_std_u[js]:.4f} ({used_ids[js]}) (thresholds {BIAS_STD_WARN_M} m, {SCALE_STD_WARN}); "
                        f"walk longer, over more of the area")
    for a, sj in zip(used_ids, scale_u.tolist()):
        if not abs(sj) <= MAX_PLAUSIBLE_SCALE:
            warnings.append(f"anchor {a}: the fit went astray (scale-factor error {sj:+.3f}; UWB channels are within "
                            f"+-0.1): this is not a usable calibration")
    if prob.nk:  # the ranges on each surveyed point against the point: a wrong label or site shows here
        spot = np.full((n, 2), np.nan)
        spot[prob.known_k] = prob.known_target.reshape(-1, 2) / prob.known_w
        on = np.isfinite(spot[prob.kk, 0])
        points_xy, group = np.unique(np.round(spot[prob.kk[on]], 6), axis=0, return_inverse=True)
        miss = np.abs(zw[on]) * sigma
        median_miss = np.array([median(miss[group.ravel() == g]) for g in range(len(points_xy))])
        g = int(np.argmax(median_miss))
        if median_miss[g] > KNOWN_DISAGREE_SIGMAS * sigma:
            warnings.append(f"the ranges on the surveyed point at ({points_xy[g][0]:.2f}, {points_xy[g][1]:.2f}) miss "
                            f"it by {median_miss[g]:.2f} m (median): a wrong point label or site coordinates? The "
                            f"channel errors are then wrong too")
    unused = [a for a, c in zip(ids, counts.tolist()) if c == 0]
    if unused:
        warnings.append(f"no range to anchor(s) {', '.join(unused)}: their channel errors are not estimated")
    return warnings
