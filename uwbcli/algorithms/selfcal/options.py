"""selfcal's constants and its options (:class:`SelfCalOptions`, validated in one place)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from uwbcli.algorithms.integrity import IntegrityLimits
from uwbcli.algorithms.robust import LOSSES, RANGE_LOSS_K, Loss
from uwbcli.errors import UwbError

BIAS_PRIOR_SIGMA_M = 1.0  # prior B_j ~ N(0, 1 m^2)
SCALE_PRIOR_SIGMA = 0.05  # prior s_j ~ N(0, 0.05^2) (Table 1: 0.007-0.051)
CHANNEL_FIT_ACCEL_PSD = 20.0  # pass 1's motion prior is at least this loose (m^2/s^3): see self_calibrate
CHANNEL_PIN_SIGMA = 1e-6  # pass 2 holds the channels at pass 1's estimates by priors this tight
KNOWN_SIGMA_M = 0.02  # 1-sigma of a surveyed point's position (a tag stood on a marked spot)
KNOWN_DISAGREE_SIGMAS = 3.0  # a surveyed point whose ranges miss it by more (median, in range sigmas): warned
BIAS_DRAWS = 16  # noise draws that average the second-order bias term (about 3 % of it stays as scatter)
NOISE_DRAWS = 8  # noise draws that measure a fitted residual's share of the noise variance
REJECT_SIGMA = 3.0  # a range whose final residual exceeds this many sigmas counts as rejected
INIT_FIX_SIGMA = 1.5  # the ILS fixes' assumed 1-sigma, in range sigmas (a typical GDOP), for the first smoothing
IRLS_ROUNDS = 8  # robust losses: at most this many reweighted refits
LSMR_TOL = 1e-10  # the trust-region subproblem's lsmr tolerances (scipy's default stalls on the weak direction)
CORR_MIN_SAMPLES = 2.0  # a channel whose residual correlation time is below this many samples counts as white
DT_FLOOR_S = 0.01  # Q(dt) uses max(dt, this): keeps 100 Hz logs with 1 ms steps well conditioned
DEFAULT_MAX_NFEV = 100  # the solver's evaluation budget per fit
# the LM's damping at a fit's start, relative to diag(J^T J): Nielsen's update divides it by at most 3 an
# iteration, so 1e-6 held back the steps along the weak, low-frequency track directions of 100 Hz logs (whose
# diagonal the motion rows dominate) for several iterations (LIAS dynamic-fast 194 LM iterations, 118 with 1e-8)
LM_INITIAL_DAMPING = 1e-8
START_BIAS_ROUNDS = 1  # the start: ILS fixes, then the median biases at them (more rounds, fixes on corrected ranges,
# moved the optimum by < 1e-8 m and saved at most one LM iteration for one more robust ILS solve of every epoch)
# progress (uwbcli.algorithms.progress): the LM iterations the IRLS rounds of a fit usually take (measured on
# 10 min and 1 h walks, Newton's steps after the first: 7, 4, 3, 3, 2, 2, 2, 2; Gauss-Newton's were 8, 6, 5, 4, 3,
# 3, 3, 2), each round's share of a fit's bar
ROUND_ITERATIONS = (7, 4, 3, 3, 2, 2, 2, 2)  # one per round up to IRLS_ROUNDS (later rounds: the last)
# ... and the other steps' time in LM iterations of the same walk (CPU time, Huber; 10 min walk / 1 h walk;
# re-measured in issue 18's fifth round, after Newton's steps and the one-solve start)
PROGRESS_START = 6.0  # the per-epoch fixes and median biases, initial_guess (6.0 / 6.2)
PROGRESS_SMOOTH = 1.3  # pass 1's problem built and the first smoothing of those fixes (1.3 / 1.2)
PROGRESS_FACTOR = 0.5  # the normal matrix factored at pass 1's solution, the channel covariance (1 / 0.2)
PROGRESS_NOISE = 3.4  # the channels' noise, 2 x NOISE_DRAWS first-order draws (3.5 / 3.4)
PROGRESS_BIAS = 4.0  # the second-order bias, BIAS_DRAWS draws; scaled by bias_draws (3.5 / 4.4)
PROGRESS_TRACK_FIT = 0.64  # pass 2's LM iterations, as a share of pass 1's: it starts at pass 1's solution (16 / 25)
PROGRESS_COVARIANCE = 1.8  # the track's position covariance (2.0 / 1.6)

Solver = Literal["lm", "scipy"]  # own Levenberg-Marquardt with a direct sparse solve; scipy's least_squares
SOLVERS: tuple[Solver, ...] = ("lm", "scipy")
BiasCorrection = Literal["second-order", "none"]
BIAS_CORRECTIONS: tuple[BiasCorrection, ...] = ("second-order", "none")

# observability warnings
MIN_DURATION_S = 20.0
MIN_EXTENT_M = 1.0
MIN_CHANNEL_RANGES = 20  # an anchor with fewer ranges is left out (its bias and scale cannot be told apart)
MIN_SOLVABLE_SHARE = 0.5  # below this share of epochs with >= 3 anchors the track rests on the motion prior
MAX_PLAUSIBLE_SCALE = 0.5  # |s_j| beyond it (UWB channels are within +-0.1): the fit went astray
MIN_DISTANCE_SPREAD_M = 1.0  # per channel: max - min tag-anchor distance; below it s_j and B_j trade
BIAS_STD_WARN_M = 0.05
SCALE_STD_WARN = 0.01
REJECTED_SHARE_WARN = 0.10

# the observability verdict (docs/selfcal.md, "When selfcal refuses")
STRAIGHT_MIN_WIDTH_M = 0.5  # the walk's fixes spread less than this across their main axis: a nearly straight walk
STRAIGHT_MIN_WIDTH_SHARE = 0.1  # ... or less than this share of their spread along it
EXTENT_PERCENTILE = 5.0  # the fixes' spread along an axis: the 5th to 95th percentile (robust to outlying fixes)
MAX_POSITION_SIGMA_M = 0.35  # a row whose position 1-sigma (channels' share included) exceeds this is suspect
NEIGHBOUR_WINDOW_S = 1.0  # a row is ok only if at most NEIGHBOUR_FAIL_SHARE of the rows within this many seconds
NEIGHBOUR_FAIL_SHARE = 0.5  # ... failed their own test (result.neighbours_pass)
MOTION_MOVING = "moving"
MOTION_STRAIGHT = "straight"
MOTION_STATIC = "static"


@dataclass(frozen=True)
class SelfCalOptions:
    """How :func:`~uwbcli.algorithms.selfcal.self_calibrate` solves (the data and the tuning are its arguments).

    ``loss``: "linear", "huber" (corner ``robust_k`` sigmas, default 1.5) or "cauchy" (scale default 2.385).
    ``correlated_noise``: after the first fit, each channel's residual correlation time tau_j (samples) is
    measured and its ranges re-weighted by 1 / tau_j, then refitted (white channels, tau_j < 2, keep theirs).
    ``bias_correction``: "second-order" subtracts the joint estimate's O(sigma^2) bias (``bias_draws`` noise
    draws seeded by ``seed``); "none" keeps the raw estimate. ``solver``: "lm" (Levenberg-Marquardt with a
    direct banded/Schur solve per step) or "scipy" (``least_squares``, trf/lsmr; slow on 100 Hz logs).
    ``known_sigma_m``: the 1-sigma of the positions given as ``known_xy``. ``covariance``: the track's
    position sigmas (``sx``, ``sy``; NaN without). ``integrity``: the bounds a channel estimate must stay
    within (``max_bias_m``, ``max_scale_error``; a channel beyond them is held at 0 and refitted) and each
    row's integrity test (:mod:`uwbcli.algorithms.integrity`).
    """

    loss: Loss = "linear"
    bias_prior_sigma_m: float = BIAS_PRIOR_SIGMA_M
    scale_prior_sigma: float = SCALE_PRIOR_SIGMA
    robust_k: float | None = None
    covariance: bool = True
    bias_correction: BiasCorrection = "second-order"
    bias_draws: int = BIAS_DRAWS
    seed: int = 0
    max_nfev: int | None = None
    solver: Solver = "lm"
    correlated_noise: bool = True
    known_sigma_m: float = KNOWN_SIGMA_M
    integrity: IntegrityLimits = field(default_factory=IntegrityLimits)

    def validate(self) -> None:
        """Raises :class:`UwbError` for an unknown loss, solver or bias correction, or a bad scale."""
        if self.loss not in LOSSES:
            raise UwbError(f"unknown loss {self.loss!r} (known: {', '.join(LOSSES)})")
        if self.solver not in SOLVERS:
            raise UwbError(f"unknown solver {self.solver!r} (known: {', '.join(SOLVERS)})")
        if self.bias_correction not in BIAS_CORRECTIONS:
            raise UwbError(f"unknown bias correction {self.bias_correction!r} (known: {', '.join(BIAS_CORRECTIONS)})")
        if self.robust_k is not None and not self.robust_k > 0:
            raise UwbError(f"the robust loss's scale must be positive, got {self.robust_k}")
        if not (math.isfinite(self.known_sigma_m) and self.known_sigma_m > 0):
            raise UwbError(f"the known positions' 1-sigma must be a positive number, got {self.known_sigma_m}")

    @property
    def loss_k(self) -> float:
        """The robust loss's scale in range sigmas (``robust_k``, else the loss's own; unused when linear)."""
        return float(self.robust_k if self.robust_k is not None else RANGE_LOSS_K.get(self.loss, 1.0))

    @property
    def evaluations(self) -> int:
        return self.max_nfev or DEFAULT_MAX_NFEV
