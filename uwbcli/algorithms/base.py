"""The contract every localization method follows (no I/O, no click: arrays in, rows out).

A method is built for one tag on one site's anchors and fed epochs in time order:

    est = REGISTRY["ckf-c"](anchors_xy, Tuning())
    row = est.step(t, ranges)          # ranges: (m,) metres, NaN = no range to that anchor
    row["x"], row["y"], row["status"]  # plus est.columns

``run(t, ranges)`` does a whole log of one tag at once (model-free methods vectorise it across epochs).
Filters keep their per-epoch priors and posteriors in ``history`` so that offline passes (a smoother) can use
them without re-running the filter.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, Literal

from uwbcli.algorithms.integrity import STATUS_SUSPECT, IntegrityLimits
from uwbcli.algorithms.progress import Progress, Work
from uwbcli.algorithms.robust import RANGE_LOSS_K, ROBUST_LOSSES, Loss, irls_weights, robust_cost
from uwbcli.model.record import Record

if TYPE_CHECKING:
    import numpy as np

# status values every method uses (a method may add its own, documented in docs/algorithms.md)
STATUS_OK = "ok"
STATUS_TOO_FEW = "too_few_ranges"  # fewer ranges than unknowns
STATUS_NO_CONVERGENCE = "no_convergence"
STATUS_SINGULAR = "singular_geometry"
STATUS_PREDICTED = "predicted"  # a filter had nothing to update with and only predicted
STATUS_WAITING = "waiting_for_fix"  # a filter not yet initialised


def mark_suspect(status: list[str], failed: np.ndarray | None = None) -> list[str]:
    """``status`` (changed in place, and returned) with every ``ok`` fix that failed a check made ``suspect``,
    its numbers kept: ``failed`` a per-fix mask (None: every fix failed). The one place an ``ok`` is withdrawn:
    a method's integrity test (raim.py), a replayed row (localize/ranges.py), a swapped site (swapcheck.py)."""
    import numpy as np

    for i in range(len(status)) if failed is None else np.flatnonzero(failed).tolist():
        if status[i] == STATUS_OK:
            status[i] = STATUS_SUSPECT
    return status


class Tuning(Record):
    """Tuning shared by the methods; defaults suit a walking person and a DW1000 (about 0.1 m noise)."""

    range_sigma_m: float = 0.10  # 1-sigma ranging noise, R = sigma^2 I
    accel_psd: float = 0.5  # white-acceleration PSD q (m^2/s^3) of the constant-velocity model
    bias_prior_m: float | None = None  # initial bias (-C, -EC); None: ILS-C's at the first fix (calibrated, -C: 0)
    bias_sigma_m: float = 0.5  # 1-sigma of that prior
    bias_walk: float = 1e-4  # bias random-walk PSD (m^2/s)
    velocity_sigma_mps: float = 1.0  # 1-sigma of the initial velocity
    max_iterations: int = 20  # iterative solvers (ILS, ILS-C)
    tolerance_m: float = 1e-4  # stop iterating when the step is below this
    gate_sigma: float | None = None  # filters' robust gate K (None: the default, 4; math.inf: no gate)
    # model-free methods: None = the default (DEFAULT_ROBUST_LOSS), "huber" or "cauchy" (IRLS with a consensus
    # restart), "linear" / "none" = the paper's plain least squares
    robust_loss: Loss | Literal["none"] | None = None
    robust_scale_sigmas: float | None = None  # the loss's scale c = k * test sigma; None: k of the loss
    solve_z: bool = False  # ils, ils-c: the tag height is a third unknown (full 3D; non-coplanar anchors)
    integrity: IntegrityLimits  # what a fix must pass to be "ok"
    # the reported sx, sy: (bias sigma m, scale-factor sigma) of Eq. 2's channel errors a method does not
    # estimate, added to its own covariance (channel_sigma.py); None: its defaults, by calibration; (0, 0): none.
    # Calibrated, its bias sigma is also integrity.calibrated_sigma_m (localize/methods.estimator_tuning)
    channel_sigma: tuple[float, float] | None = None

    def __init__(self, range_sigma_m: float = 0.10, accel_psd: float = 0.5, bias_prior_m: float | None = None,
                 bias_sigma_m: float = 0.5, bias_walk: float = 1e-4, velocity_sigma_mps: float = 1.0,
                 max_iterations: int = 20, tolerance_m: float = 1e-4, gate_sigma: float | None = None,
                 robust_loss: Loss | Literal["none"] | None = None, robust_scale_sigmas: float | None = None,
                 solve_z: bool = False, integrity: IntegrityLimits | None = None,
                 channel_sigma: tuple[float, float] | None = None) -> None:
        self.range_sigma_m = range_sigma_m
        self.accel_psd = accel_psd
        self.bias_prior_m = bias_prior_m
        self.bias_sigma_m = bias_sigma_m
        self.bias_walk = bias_walk
        self.velocity_sigma_mps = velocity_sigma_mps
        self.max_iterations = max_iterations
        self.tolerance_m = tolerance_m
        self.gate_sigma = gate_sigma
        self.robust_loss = robust_loss
        self.robust_scale_sigmas = robust_scale_sigmas
        self.solve_z = solve_z
        self.integrity = IntegrityLimits() if integrity is None else integrity
        self.channel_sigma = channel_sigma


DEFAULT_ROBUST_LOSS: Loss = "huber"  # the model-free methods' loss when none is asked for (docs/algorithms.md)
PLAIN_LOSSES = ("", "none", "linear")  # ``robust_loss`` values that mean plain least squares


def robust_loss_of(tuning: Tuning) -> Loss | None:
    """The robust loss a model-free method uses: ``tuning.robust_loss``, :data:`DEFAULT_ROBUST_LOSS` when it is
    None, and None (plain least squares) for "none" / "linear"."""
    loss = tuning.robust_loss
    if loss is None:
        return DEFAULT_ROBUST_LOSS
    if loss in PLAIN_LOSSES:
        return None
    if loss not in ROBUST_LOSSES:
        raise ValueError(f"unknown robust loss {loss!r} (known: none, {', '.join(ROBUST_LOSSES)})")
    return loss


def robust_scale_m(tuning: Tuning) -> float:
    """The robust loss's scale c (m): ``k * sigma_t``, sigma_t the integrity test's sigma
    (:meth:`~uwbcli.algorithms.integrity.IntegrityLimits.test_sigma`: ``max(range_sigma_m, sigma_floor_m)``
    uncalibrated, the unmodelled channel biases of a log (0.1-0.3 m) not being outliers; on calibrated ranges
    ``sqrt(range_sigma_m^2 + calibrated_sigma_m^2)``), k = ``tuning.robust_scale_sigmas`` or the loss's
    :data:`~uwbcli.algorithms.robust.RANGE_LOSS_K`."""
    loss = robust_loss_of(tuning) or "huber"
    k = tuning.robust_scale_sigmas if tuning.robust_scale_sigmas is not None else RANGE_LOSS_K[loss]
    return float(k) * tuning.integrity.test_sigma(tuning.range_sigma_m)


def robust_weight_function(tuning: Tuning) -> Callable[[np.ndarray], np.ndarray] | None:
    """IRLS weights of range residuals (metres) for the robust loss of ``tuning`` (:func:`robust_loss_of`), or
    None for least squares.

    With u = residual / c, c = :func:`robust_scale_m`: Huber w = min(1, 1/|u|), Cauchy w = 1 / (1 + u^2)
    (:func:`~uwbcli.algorithms.robust.irls_weights` at scale 1). A NaN residual (no range) gets weight 1 (the
    callers mask missing ranges themselves).
    """
    import numpy as np

    loss = robust_loss_of(tuning)
    if loss is None:
        return None
    c = robust_scale_m(tuning)
    if loss == "huber":  # irls_weights' Huber numbers (NaN gives 1) as 1 / fmax(min(|e| / c, big), 1), in place:
        scale, big, one = np.array(c), np.array(np.finfo(float).max), np.array(1.0)  # fewer operations

        def huber(residual: np.ndarray) -> np.ndarray:
            a = np.abs(residual)
            np.divide(a, scale, out=a)
            np.minimum(a, big, out=a)
            np.fmax(a, one, out=a)
            return np.divide(one, a, out=a)

        return huber

    def weights(residual: np.ndarray) -> np.ndarray:
        a = np.abs(residual) / c
        return irls_weights(loss, np.minimum(np.fmax(a, 0.0), np.finfo(float).max), 1.0)  # as nan_to_num, faster

    return weights


def robust_cost_function(tuning: Tuning) -> Callable[[np.ndarray], np.ndarray]:
    """Per epoch, the cost ``sum_i rho(e_i / c)`` of range residuals (n, m) (NaN: no range, no cost) that the
    consensus restarts compare candidates by: always the Cauchy rho at the loss's scale c, whatever the IRLS
    loss. It is redescending: one absurd range costs less than two moderate residuals (with Huber's linear
    tails a +10 m spike would outweigh two good ranges bent by 2 m each, and the wrong subset would win)."""
    import numpy as np

    loss: Loss = "cauchy"
    c = robust_scale_m(tuning)

    def cost(residual: np.ndarray) -> np.ndarray:
        return robust_cost(loss, np.abs(residual) / c, 1.0).sum(axis=1)

    return cost


class Estimator(ABC):
    """One tag's localization method. Subclasses set the class attributes and implement ``step``."""

    name: ClassVar[str]  # registry name, e.g. "ckf-c"
    family: ClassVar[str]  # "model-free" or "filter"
    summary: ClassVar[str]  # one line for `uwb methods`
    equations: ClassVar[str]  # the paper's equation numbers, e.g. "Eq. 27-31"
    # True: the method models slant ranges, |p - a_i| with the anchor's height above the tag (``anchor_dz``), and
    # is given the measured (calibrated) ranges as they are; False: it is given ranges reduced to horizontal
    slant_ranges: ClassVar[bool] = False

    def __init__(self, anchors: np.ndarray, tuning: Tuning | None = None,
                 anchor_ids: list[str] | None = None, anchor_dz: np.ndarray | None = None) -> None:
        import numpy as np

        self.anchors = np.asarray(anchors, dtype=float)[:, :2]
        self.tuning = tuning or Tuning()
        self.anchor_ids = anchor_ids or [f"A{j}" for j in range(len(self.anchors))]
        self.notes: list[str] = []  # what a run found that the user should hear (one line each; the CLI prints)
        # each anchor's height above the tag (m): z_a - tag height on a 3D site, 0 on a 2D one
        self.anchor_dz = (np.zeros(len(self.anchors)) if anchor_dz is None
                          else np.asarray(anchor_dz, dtype=float).reshape(len(self.anchors)))
        # the nominal tag height (m) the anchor_dz were taken from (localize sets it; 0 on a 2D site): a
        # full 3D method (``Tuning.solve_z``) reports its tag z as this plus its own height offset
        self.tag_height = 0.0
        # where a batch method's ``run`` reports how far it got (uwbcli.algorithms.progress); others ignore it
        self.progress: Progress | Work | None = None

    @property
    @abstractmethod
    def columns(self) -> list[str]:
        """Output columns after t, tag, x, y (always ending in "status")."""

    @abstractmethod
    def step(self, t: float, ranges: np.ndarray) -> dict[str, Any]:
        """Process one epoch; returns {"x", "y", *columns} (NaN where unknown)."""

    def run(self, t: np.ndarray, ranges: np.ndarray) -> dict[str, Any]:
        """A whole log of one tag: columns as arrays ("status" as a list). Default: ``step`` in a loop."""
        import numpy as np

        keys = ["x", "y"] + self.columns
        out: dict[str, list] = {k: [] for k in keys}
        for i in range(len(t)):
            row = self.step(float(t[i]), ranges[i])
            for k in keys:
                out[k].append(row[k])
        return {k: (v if k == "status" else np.asarray(v, dtype=float)) for k, v in out.items()}
