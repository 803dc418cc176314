"""selfcal: one batch estimate of a tag's whole trajectory and of every channel's bias and scale-factor error.

Beyond the paper (issue 8). No reference points: the walk itself calibrates the channels. The model is
paper Eq. 2 for every tag-anchor range, ``r_kj = (1 + s_j) |p_k - a_j| + B_j + u``, with a constant-velocity
motion prior between epochs, solved as one sparse nonlinear least-squares problem (:mod:`.problem`) with an
analytic sparse Jacobian, by Levenberg-Marquardt with a direct banded solve or scipy (:mod:`.solver`).

:func:`self_calibrate` in steps (:mod:`.passes`): the checked input; pass 1, the channels under a loose motion
prior, then the joint estimate's own O(sigma^2) bias measured by noise propagation and subtracted
(:mod:`.covariance`); pass 2, the track under ``tuning.accel_psd`` with the channels held; the verdict
(:mod:`.result`: statistics, statuses, observability warnings).

Robust loss (``loss="huber"`` or ``"cauchy"``) applies to the range residuals only (the motion and prior rows
stay quadratic): Huber with its corner at ``RANGE_HUBER_K`` = 1.5 sigma, Cauchy with scale ``RANGE_CAUCHY_K`` =
2.385 sigma (:mod:`uwbcli.algorithms.robust`), by iteratively reweighted least squares. See docs/selfcal.md.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from uwbcli.algorithms import jit
from uwbcli.algorithms.base import Estimator, Tuning
from uwbcli.algorithms.geometry import MIN_RANGES
from uwbcli.algorithms.progress import Progress, Work, work_of
from uwbcli.algorithms.robust import Loss
from uwbcli.algorithms.selfcal.astray import fitting_ranges, leave_out, rejected_share
from uwbcli.algorithms.selfcal.options import (
    MIN_EXTENT_M,
    MOTION_STATIC,
    MOTION_STRAIGHT,
    PROGRESS_START,
    REJECT_SIGMA,
    REJECTED_SHARE_WARN,
    SelfCalOptions,
)
from uwbcli.algorithms.selfcal.passes import (
    ChannelPass,
    Start,
    Walk,
    channel_steps,
    checked_walk,
    fit_channels,
    fit_track,
    out_of_bounds,
    start_of,
    track_steps,
)
from uwbcli.algorithms.selfcal.result import SelfCalResult, verdict
from uwbcli.algorithms.selfcal.solver import FitOptions
from uwbcli.errors import UwbError


def self_calibrate(t: np.ndarray, ranges: np.ndarray, anchors_xy: np.ndarray, tuning: Tuning | None = None,
                   loss: Loss | None = None, anchor_ids: list[str] | None = None, *,
                   anchor_dz: np.ndarray | None = None, known_xy: np.ndarray | None = None,
                   options: SelfCalOptions | None = None, progress: Progress | Work | None = None,
                   **option_fields: Any) -> SelfCalResult:
    """Batch trajectory + per-channel bias and scale-factor error of one tag's walk (see the module text).

    ``t`` (n,) seconds, non-decreasing; ``ranges`` (n, m) metres, NaN = no range; ``anchors_xy`` (m, 2).
    ``anchor_dz`` (m,): anchor height minus tag height for 3D ranges (the model then uses the 3D distance, so
    the channel errors are those of the raw ranges); default 0 (ranges already horizontal).
    ``known_xy`` (n, 2): the surveyed position of epochs the tag stood on a reference point (NaN elsewhere), as
    rows ``(x_k - px) / known_sigma_m``, ``(y_k - py) / known_sigma_m``.
    How it solves: ``options`` (:class:`SelfCalOptions`; default loss "linear"), or any of its fields as
    keywords (``loss``, ``solver="scipy"``, ``bias_correction="none"``, ``seed``, ...), which override it.
    Two passes: the channels under a loose motion prior (``max(accel_psd, CHANNEL_FIT_ACCEL_PSD)``), then the
    track under ``tuning.accel_psd`` with the channels held at their (corrected) estimates.
    ``progress``: a callback ``(done, total, stage)`` told how far the solve got (:mod:`uwbcli.algorithms.progress`;
    it ends at ``(total, total)``), or a :class:`Work` part of a larger run; it never changes the result.
    Raises :class:`UwbError` for bad input (no ranges, times going backwards, unknown loss or solver).
    """
    start = time.perf_counter()
    tuning = tuning or Tuning()
    if loss is not None:
        option_fields["loss"] = loss
    options = replace(options or SelfCalOptions(), **option_fields)
    options.validate()
    walk = checked_walk(t, ranges, anchors_xy, anchor_ids, anchor_dz, known_xy)
    if len(walk.t) >= jit.AOT_MIN_EPOCHS:  # the compiled banded Cholesky (algorithms/banded.py) when it is built:
        jit.load_kernels()  # binding costs a few ms; never built or JIT-compiled for a calibration (plain: LAPACK)
    fit_options = FitOptions(options.loss, options.loss_k, options.solver, options.evaluations)
    channel_weight = sum(w for _, w in channel_steps(options, fit_options))
    work = work_of(progress).plan(("start", PROGRESS_START), ("channels", channel_weight),
                                  ("track", sum(w for _, w in track_steps(options, fit_options))))
    work.part("start")
    import scipy.linalg  # noqa: F401  (the passes' own, loaded before the bar's first step: a first run's 0.3-0.5 s
    import scipy.sparse  # noqa: F401  of imports would otherwise count as solving speed and inflate the ETA 3-10x)
    begin = start_of(walk, tuning)
    held = np.zeros(walk.n_used, dtype=bool)
    if begin.motion == MOTION_STATIC and known_xy is None:
        held[:] = True
        walk.warnings.append(f"the tag hardly moved (its fixes spread {begin.length_m:.2f} m, < {MIN_EXTENT_M:.0f} m): "
                             f"too little motion to observe the channel errors (a static tag cannot tell a bias from a "
                             f"position: they are not separable); they are held at 0, not estimated, and the track is "
                             f"that of the uncalibrated ranges")
    elif begin.motion == MOTION_STRAIGHT:
        walk.warnings.append(f"the walk is nearly straight (its fixes spread {begin.width_m:.2f} m across "
                             f"{begin.length_m:.2f} m of length): the track's sideways offset and the channel errors "
                             f"trade, so they are weakly observable (walk a loop over the area)")
    channels = fit_channels(walk, tuning, options, fit_options, begin, held, work.part("channels"))
    used_ids = [a for a, u in zip(walk.ids, walk.used) if u]
    astray = np.zeros(walk.n_used, dtype=bool)
    channels, held = _hold_astray(walk, tuning, options, fit_options, begin, channels, held, astray, work, used_ids)
    track = fit_track(walk, tuning, options, fit_options, channels, work.part("track"))
    result = verdict(walk, channels, track, options, float(tuning.range_sigma_m), time.perf_counter() - start,
                     begin.motion, astray)
    work.finish()
    return result


def _hold_astray(walk: Walk, tuning: Tuning, options: SelfCalOptions, fit_options: FitOptions, begin: Start,
                 channels: ChannelPass, held: np.ndarray, astray: np.ndarray, work: Work,
                 used_ids: list[str]) -> tuple[ChannelPass, np.ndarray]:
    """Channels faulted over part of the log, one at a time, until none is left: first the one furthest beyond
    the integrity bounds, then (all within them) the one with the largest share of ranges beyond
    ``REJECT_SIGMA`` (above ``REJECTED_SHARE_WARN``). Its faulted ranges are left out (:func:`_leave_out_faulted`,
    once per channel: the probe track leaves out it and the channels held astray) and the channels refitted;
    a channel beyond the bounds whose ranges cannot be sorted so is held at 0 (``held``, ``astray`` set) and
    the channels refitted. Returns the channels and ``held``."""
    mu = walk.n_used
    tried = np.zeros(mu, dtype=bool)
    for _ in range(2 * mu):
        excess = out_of_bounds(channels, options)
        share = np.where(held, 0.0, rejected_share(channels.problem, channels.z))
        ns, j = channels.problem.ns, int(np.argmax(excess))
        found = (f"anchor {used_ids[j]}: the fit went astray (bias {channels.z[ns + j]:+.3f} m, scale-factor error "
                 f"{channels.z[ns + mu + j]:+.4f}; bounds {options.integrity.max_bias_m:g} m, "
                 f"{options.integrity.max_scale_error:g})")
        if not excess.any():  # within the bounds: a channel with many ranges beyond REJECT_SIGMA may be faulted
            j = int(np.argmax(np.where(tried, 0.0, share)))
            if tried[j] or not share[j] > REJECTED_SHARE_WARN:
                break
            found = (f"anchor {used_ids[j]}: {100 * share[j]:.0f} % of its ranges are beyond {REJECT_SIGMA:g} sigma "
                     f"of the fit")
        stage = f"{work.stage + ': ' if work.stage else ''}channels, {used_ids[j]}"
        if not tried[j]:
            tried[j] = True
            left = _leave_out_faulted(walk, tuning, options, fit_options, begin, held, astray | (np.arange(mu) == j),
                                      j)
            if left:
                walk.warnings.append(f"{found}: {left}")
                channels = fit_channels(walk, tuning, options, fit_options, begin, held,
                                        work.part("channels", f"{stage}'s faulted ranges left out"))
                continue
        if not excess.any():
            continue
        walk.warnings.append(f"{found}: its channel errors are held at 0 (NLOS-ridden anchor? wrong site?)")
        held = held.copy()
        held[j] = astray[j] = True
        channels = fit_channels(walk, tuning, options, fit_options, begin, held, work.part("channels", f"{stage} held"))
    return channels, held


def _leave_out_faulted(walk: Walk, tuning: Tuning, options: SelfCalOptions, fit_options: FitOptions,
                       begin: Start, held: np.ndarray, out: np.ndarray, j: int) -> str:
    """Channel ``j``'s (index among the used anchors) faulted ranges left out of ``walk.ranges`` (:mod:`.astray`):
    the track fitted without the channels ``out`` (bool per used anchor: ``j`` and those held astray), ``j``'s
    ranges that do not fit it (or cannot be tested) set NaN; what was done, in words. "" (the walk unchanged)
    when too few of its ranges fit, none of its tested ranges misfits (untestable ones alone leave nothing out),
    or fewer than ``MIN_RANGES`` anchors are left."""
    if walk.n_used - int(out.sum()) < MIN_RANGES:
        return ""
    probe, probe_start = leave_out(walk, begin, out)
    probe_channels = fit_channels(probe, tuning, options, fit_options, probe_start, held[~out])
    states = probe_channels.problem.split(probe_channels.z)[0][:, :2]
    a = int(np.flatnonzero(walk.used)[j])
    fitting = fitting_ranges(walk, probe, states, a, float(tuning.range_sigma_m), options.integrity.max_bias_m)
    fits, testable = fitting.fits, fitting.testable
    had = np.isfinite(walk.ranges[:, a])
    k = np.flatnonzero(had & testable & ~fits)  # the tested misfits: nothing is left out for untestable ones alone
    if not fits.any() or not len(k):
        return ""
    untested = int(np.count_nonzero(had & ~testable))
    walk.ranges[:, a] = np.where(fits, walk.ranges[:, a], np.nan)
    when = f"{walk.t[k[0]] - walk.t[0]:.2f} to {walk.t[k[-1]] - walk.t[0]:.2f} s into the log"
    said = (f"{len(k)} of {int(had.sum())} of its ranges ({when}) do not fit a channel within the bounds (a fault "
            f"over part of the log?)")
    if np.isfinite(fitting.other_bias_m):
        said += (f"; the channel changes level there ({fitting.other_bias_m:+.2f} m, also within the bounds): the "
                 f"level nearer 0 is kept")
    if untested:
        said += f"; {untested} more cannot be tested (too few other ranges on their rows)"
    return (f"{said}: they are left out (their rows fixed and tested on their other ranges) and the channel "
            f"estimated from the other {int(fits.sum())}")


class SelfCal(Estimator):
    """The registry's face of :func:`self_calibrate`: a whole log at once (``run``), never a live stream."""

    name = "selfcal"
    family = "batch"
    summary = "Batch self-calibration: whole track + per-anchor bias and scale error, CV prior, robust LSQ"
    equations = "Eq. 2 (+ CV motion prior, beyond the paper)"
    slant_ranges = True  # Eq. 2 on the slant ranges, with each anchor's height above the tag

    def __init__(self, anchors: np.ndarray, tuning: Tuning | None = None, anchor_ids: list[str] | None = None,
                 loss: Loss | None = None, anchor_dz: np.ndarray | None = None) -> None:
        super().__init__(anchors, tuning, anchor_ids, anchor_dz)
        chosen = loss or self.tuning.robust_loss or "huber"  # `--robust` chooses; "none" is plain least squares
        # the channels' bounds and each row's test: the run's integrity limits (--max-bias, --integrity-alpha, the
        # calibrated test sigma of localize/methods.estimator_tuning), as every other method's
        self.options = SelfCalOptions(loss="linear" if chosen == "none" else chosen, integrity=self.tuning.integrity)
        self.options.validate()
        self.loss: Loss = self.options.loss
        self.result: SelfCalResult | None = None

    @property
    def columns(self) -> list[str]:
        return (["vx", "vy"] + [f"bias_{a}" for a in self.anchor_ids]
                + [f"scale_{a}" for a in self.anchor_ids] + ["sx", "sy", "status"])

    def step(self, t: float, ranges: np.ndarray) -> dict[str, Any]:
        raise UwbError("selfcal works on a whole log; it cannot run on a live stream")

    def run(self, t: np.ndarray, ranges: np.ndarray) -> dict[str, Any]:
        """The whole log at once; rows out in the order they came in (solved in time order: a log whose rows
        are not, e.g. merged captures, is sorted first). ``self.result`` keeps the time-ordered solution."""
        t = np.asarray(t, dtype=float)
        order = np.argsort(t, kind="stable")
        res = self_calibrate(t[order], np.asarray(ranges, dtype=float)[order], self.anchors, self.tuning,
                             anchor_ids=self.anchor_ids, anchor_dz=self.anchor_dz, options=self.options,
                             progress=self.progress)
        self.result = res
        self.notes.extend(f"selfcal: {w}" for w in res.warnings)  # the verdict: uwb localize and bench print it
        back = np.empty_like(order)
        back[order] = np.arange(len(order))
        n = len(res.x)
        out: dict[str, Any] = {"x": res.x[back], "y": res.y[back], "vx": res.vx[back], "vy": res.vy[back]}
        for j, a in enumerate(self.anchor_ids):
            out[f"bias_{a}"] = np.full(n, res.bias_m[j])
        for j, a in enumerate(self.anchor_ids):
            out[f"scale_{a}"] = np.full(n, res.scale_factor_error[j])
        out["sx"], out["sy"], out["status"] = res.sx[back], res.sy[back], [res.status[k] for k in back]
        return out
