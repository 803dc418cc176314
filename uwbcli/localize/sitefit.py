"""A log's epochs fixed on a site, and what their residuals say about the channels: every range's residual
(:func:`fix_residuals`), the whole log's common bias (:func:`common_bias`), one bias per anchor
(:func:`channel_biases`), how far the tag moves as the ranges alone tell it (:func:`range_spread`), and which
exchanges of two anchors the ranges can tell apart (:func:`distinct_exchanges`). The
swap test (:mod:`.swapcheck`) and the doctor's residual checks and walk-fit starts (:mod:`uwbcli.doctor`) share
them."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from uwbcli.model.median import median

if TYPE_CHECKING:
    import numpy as np

BIAS_FROM_ANCHORS = 5  # from this many anchors on, every fix has a common bias unknown of its own (ILS-C)
BIAS_RANGE_M = (-1.0, 2.0)
BIAS_STEP_M = 0.25
BIAS_TOLERANCE_M = 0.005
BIAS_FIT_ITERATIONS = 8  # Gauss-Newton steps of the biases per anchor (channel_biases); ends at BIAS_TOLERANCE_M
CHANNEL_BIAS_M = 2.0  # channel_biases: a bias per anchor within this of the common bias it starts from
BIAS_EPOCHS = 400  # the common bias is searched on this many epochs, evenly spread (swapcheck.SWAP_EPOCHS)
IQR_SIGMA = 1.349  # a normal's interquartile range in standard deviations
SYMMETRY_M = 0.05  # an exchange that keeps every anchor-anchor distance within this is a symmetry of the layout
Pair = tuple[str, str]


def evenly_spread(n: int, k: int) -> np.ndarray:
    """The indices of at most ``k`` of ``n`` rows, evenly spread over them, first and last included."""
    import numpy as np

    return np.unique(np.linspace(0, n - 1, min(k, n)).astype(int))


def fix_residuals(anchors_xy: np.ndarray, ranges: np.ndarray, common_bias_m: float = 0.0, robust: bool = True
                  ) -> np.ndarray:
    """Residuals (n, m) of every range against its epoch's fix (NaN: no range or no fix), the ranges less
    ``common_bias_m``; ``robust=False``: plain least squares (the bias search and the swap test, which score by
    the median absolute residual: robust already, and an order of magnitude faster on a wrong site)."""
    return _fit_residuals(anchors_xy, ranges - common_bias_m, robust)[2]


def _fit_residuals(anchors_xy: np.ndarray, ranges: np.ndarray, robust: bool) -> tuple[Any, np.ndarray, np.ndarray]:
    """(model, fixes, residuals) of :func:`site_fixes` on ``ranges``: the residuals (n, m) of every range against
    its epoch's fix, NaN where there is no range or no fix."""
    import numpy as np

    model, x = site_fixes(anchors_xy, ranges, robust)
    with np.errstate(invalid="ignore"):
        res = model.residuals(ranges, np.nan_to_num(x))
    res[~np.isfinite(x).all(axis=1)] = np.nan
    return model, x, np.where(np.isfinite(ranges), res, np.nan)


def site_fixes(anchors_xy: np.ndarray, ranges: np.ndarray, robust: bool) -> tuple[Any, np.ndarray]:
    """Every epoch's ILS fix (ILS-C from :data:`BIAS_FROM_ANCHORS` anchors; NaN: too few ranges): the robust one of
    ``uwb localize --algo ils`` on uncalibrated ranges (its Huber scale from the floor's sigma; on ranges a table
    covers, localize's is the calibrated test sigma's: localize/methods.estimator_tuning), or (``robust=False``)
    its plain Gauss-Newton fix from the DSRM start; both by :func:`~uwbcli.algorithms.ils.ils_fixes`, without the
    integrity test and covariance no residual needs."""
    from uwbcli.algorithms.base import Tuning
    from uwbcli.algorithms.ils import ils_fixes, model_for

    model = model_for(anchors_xy, None, len(anchors_xy) >= BIAS_FROM_ANCHORS)
    tuning = Tuning() if robust else Tuning(robust_loss="none")
    return model, ils_fixes(anchors_xy, ranges, tuning, model.with_bias, model=model)


def common_bias(anchors_xy: np.ndarray, ranges: np.ndarray) -> float:
    """The whole log's common bias: 0 on a site with a per-epoch bias unknown (:data:`BIAS_FROM_ANCHORS`);
    else the grid value with the smallest median absolute residual, on a subset of epochs, refined by
    golden-section search around it to :data:`BIAS_TOLERANCE_M` (docs/doctor.md "Residuals")."""
    import numpy as np

    if len(anchors_xy) >= BIAS_FROM_ANCHORS or not len(ranges):
        return 0.0
    sub = ranges[evenly_spread(len(ranges), BIAS_EPOCHS)]

    def cost(b: float) -> float:
        value = median_abs(fix_residuals(anchors_xy, sub, b, robust=False))
        return value if np.isfinite(value) else np.inf

    lo, hi = BIAS_RANGE_M
    grid = np.arange(lo, hi + BIAS_STEP_M / 2, BIAS_STEP_M)
    best = float(grid[int(np.argmin([cost(b) for b in grid]))])
    a, b = best - BIAS_STEP_M, best + BIAS_STEP_M
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = cost(c), cost(d)
    while b - a > BIAS_TOLERANCE_M:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = cost(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = cost(d)
    return round((a + b) / 2.0, 4)


def channel_biases(anchors_xy: np.ndarray, ranges: np.ndarray, start_m: float = 0.0) -> tuple[np.ndarray, float]:
    """One bias per anchor (column) for the whole of ``ranges``, and the median absolute residual at them (the
    fit's objective), from ``start_m`` on every anchor: the ranges less the biases fixed by plain least squares
    (:func:`site_fixes`), then a Gauss-Newton step of the biases with the fixes eliminated,
    ``(sum_t P_t) db = sum_t P_t e_t``, ``P_t = W - W H (H^T W H)^-1 H^T W`` the epoch's residual projector (Huber
    weights ``W`` at 1.5x the residuals' MAD scale), halved while it does not lower the median (a wrong site's
    steps overshoot), each bias within :data:`CHANNEL_BIAS_M` of ``start_m``; until the step is below
    :data:`BIAS_TOLERANCE_M` (at most :data:`BIAS_FIT_ITERATIONS`). From :data:`BIAS_FROM_ANCHORS` anchors on the
    biases' common part is absorbed by the fixes' bias unknown (the least-norm step is taken)."""
    import numpy as np

    m = len(anchors_xy)
    b = np.full(m, float(start_m))

    def at(b: np.ndarray) -> tuple[Any, np.ndarray, np.ndarray, float]:
        model, x, res = _fit_residuals(anchors_xy, ranges - b, robust=False)
        value = median_abs(res)
        return model, x, res, value if np.isfinite(value) else np.inf

    model, x, res, value = at(b)
    for _ in range(BIAS_FIT_ITERATIONS):
        have = np.isfinite(res)
        if not have.any():
            break
        e = np.where(have, res, 0.0)
        diff = np.nan_to_num(x)[:, None, :2] - anchors_xy[None, :, :2]
        h = diff / np.maximum(np.hypot(diff[..., 0], diff[..., 1]), 1e-9)[..., None]
        if model.with_bias:
            h = np.concatenate([h, np.ones(h.shape[:2] + (1,))], axis=2)
        c = 1.5 * max(1.4826 * median(np.abs(e[have])), 1e-3)
        w = np.where(have, np.minimum(1.0, c / np.maximum(np.abs(e), 1e-12)), 0.0)
        wh = w[..., None] * h
        gram = np.einsum("tja,tjb->tab", wh, h)
        gram[np.abs(np.linalg.det(gram)) < 1e-12] = np.eye(gram.shape[1])  # no fix: its projector is 0 (w = 0)
        proj = np.einsum("tj,jk->tjk", w, np.eye(m)) - np.einsum("tja,tab,tkb->tjk", wh, np.linalg.inv(gram), wh)
        a = proj.sum(axis=0)
        step = np.linalg.lstsq(a + 1e-9 * max(float(np.trace(a)), 1.0) * np.eye(m),
                               np.einsum("tjk,tk->j", proj, e), rcond=None)[0]
        for _ in range(4):  # halve a step that does not lower the median
            trial = np.clip(b + step, start_m - CHANNEL_BIAS_M, start_m + CHANNEL_BIAS_M)
            got = at(trial)
            if got[3] < value:
                break
            step = step / 2.0
        if got[3] >= value:
            break
        b, (model, x, res, value) = trial, got
        if np.abs(step).max() < BIAS_TOLERANCE_M:
            break
    return b, value


def median_abs(res: np.ndarray) -> float:
    import numpy as np

    have = res[np.isfinite(res)]
    return median(np.abs(have)) if len(have) else float("nan")


def range_spread(ranges: np.ndarray) -> float:
    """How far the tag moves (m, RMS about its mean position) as the ranges alone tell it, whatever the anchors'
    labels (an exchange of columns leaves every channel's spread; a swapped site's fixes draw together). A small
    move d changes range j by d . u_j (u_j: the unit vector to anchor j), so the channels' variances sum
    to tr(C sum_j u_j u_j^T), about (m/2) tr(C) with the anchors around the tag: the spread
    sqrt(tr C) = sqrt((2/m) sum_j sigma_j^2). Each channel's sigma_j is its interquartile range over
    :data:`IQR_SIGMA` (robust: NLOS spikes on a still tag, 10 % of its ranges, made a plain one read 0.56 m);
    the channels with fewer than 2 ranges do not count (0 with none)."""
    import numpy as np

    ranged = np.isfinite(ranges).sum(axis=0) >= 2
    if not ranged.any():
        return 0.0
    q75, q25 = np.nanpercentile(ranges[:, ranged], [75, 25], axis=0)
    return float(np.sqrt(2.0 * np.mean(((q75 - q25) / IQR_SIGMA) ** 2)))


Exchange = tuple["np.ndarray", Pair, list[Pair]]


def distinct_exchanges(anchor_ids: list[str], anchors_xy: np.ndarray) -> tuple[list[Exchange], list[Pair]]:
    """Every exchange of two anchors that the ranges can tell from the site and from each other: (the anchor
    order that exchanges them, the pair, the pairs that give the same site up to a rigid motion), and the pairs
    whose exchange keeps every anchor-anchor distance (within :data:`SYMMETRY_M`: a symmetry, untestable)."""
    import numpy as np

    dist = np.hypot(*(anchors_xy[:, None, :] - anchors_xy[None, :, :]).transpose(2, 0, 1))
    groups: list[tuple[np.ndarray, Pair, list[Pair], np.ndarray]] = []
    symmetric = []
    for i in range(len(anchor_ids)):
        for j in range(i + 1, len(anchor_ids)):
            order = np.arange(len(anchor_ids))
            order[[i, j]] = [j, i]
            swapped = dist[np.ix_(order, order)]
            pair = (anchor_ids[i], anchor_ids[j])
            if np.abs(swapped - dist).max() < SYMMETRY_M:
                symmetric.append(pair)
                continue
            # the same site as an exchange already listed, up to a rigid motion (a rectangle's 180-degree
            # turn makes exchanging A0, A2 the same as exchanging A1, A3): no range tells them apart
            same = next((g for g in groups if np.abs(g[3] - swapped).max() < SYMMETRY_M), None)
            if same is not None:
                same[2].append(pair)
            else:
                groups.append((order, pair, [], swapped))
    return [(order, pair, alike) for order, pair, alike, _ in groups], symmetric
