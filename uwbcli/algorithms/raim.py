"""The integrity test of a model-free fix and the status it gives (docs/algorithms.md "Status and
integrity"): the consistency and plausibility test (:func:`integrity`, over :mod:`uwbcli.algorithms.integrity`),
verifiability (:func:`verified`: spare ranges after exclusions, RAIM's protection level, the mirror test), the
consensus ambiguity test (:func:`ambiguous`) and the ``suspect`` marking. Arrays as in
:mod:`uwbcli.algorithms.geometry`.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import lru_cache
from itertools import combinations

import numpy as np

from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.geometry import (
    _EPS,
    MIN_RANGES,
    distances,
    fix_covariance,
    jacobian,
    range_residuals,
    solve_normal_into,
)
from uwbcli.algorithms.integrity import chi2_threshold, consistent, plausible, site_box, zero_bias
from uwbcli.algorithms.robust import REJECT_WEIGHT

MIRROR_MAX_RANGES = 4  # the mirror test (mirror_ambiguous): epochs of up to this many ranges (2 faults at once)
_MIRROR_CHUNK = 1 << 16  # mirror_ambiguous: (rows, anchor pairs) elements at a time


def fault_slopes(anchors: np.ndarray, p: np.ndarray, used: np.ndarray, unknowns: int, dz: np.ndarray | None = None,
                 zero_bias: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RAIM's slopes (Brown 1992; Walter & Enge 1995) per epoch and range: ``(move, tested, bare)``. ``move``
    (n, m, 2): the horizontal move of the fix p (n, >= 2) that a fault on range i (of the ``used`` ones) causes
    per unit of the test statistic's square root it leaves, in test sigmas: with ``A = (H^T H)^-1 H^T`` and
    ``S = I - H A``, a fault f moves the fix by ``A[:2, i] f`` and the statistic by ``S_ii f^2 / sigma^2``, so
    ``move_i = A[:2, i] / sqrt(S_ii)`` (in test sigmas: times sigma, metres; its norm is the slope). ``tested``
    (n,): where the slopes are bounds at all (a spare range, or the zero-bias test: the conditioning of H^T H good);
    ``bare`` (n,): the epochs without a spare range whose slopes are the zero-bias test's (``zero_bias``:
    calibrated ranges, a bias unknown, :func:`~uwbcli.algorithms.integrity.zero_bias`): the fault moves the bias
    estimate by ``A[b, i]`` per metre against ``b^2 <= chi2 sigma^2 [(H^T H)^-1]_bb``, so
    ``move_i = A[:2, i] sqrt([(H^T H)^-1]_bb) / |A[b, i]|``. A fault that moves the fix and leaves no statistic
    (S_ii = 0, or A[b, i] = 0) has an infinite move (no bound); a range not used, zero."""
    k = anchors.shape[1]
    dof = used.sum(axis=1) - unknowns
    bare = np.zeros(len(used), dtype=bool)
    if zero_bias and unknowns > k:  # the zero-bias test's slopes only where dof = 0 (the only rows using them)
        bare = dof == 0
    _, H = jacobian(anchors, np.nan_to_num(p[:, :k]), unknowns > k, dz)
    H = H * used[..., None]
    N = np.einsum("nmi,nmj->nij", H, H)
    N, Ht = np.moveaxis(N, 0, -1), np.moveaxis(H, 0, -1)  # (u, u, n) and (m, u, n): solve_normal's layout
    move = np.zeros(used.shape + (2,))
    a = np.empty(Ht.shape[1:])
    tested = (dof > 0) | bare
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if bare.any():  # [(H^T H)^-1]_bb, N^-1 e_b's last entry
            e_b = np.zeros(Ht.shape[1:])
            e_b[-1] = 1.0
            n_bb = solve_normal_into(N, e_b, np.empty_like(e_b))[0][-1].copy()
        for i in range(len(Ht)):  # A's column i, N^-1 h_i, in closed form for all epochs at once
            _, well = solve_normal_into(N, Ht[i], a)  # the same N each time: its conditioning once
            if i == 0:
                tested = tested & well
            s_ii = 1.0 - np.einsum("un,un->n", Ht[i], a)
            moves = np.hypot(a[0], a[1]) > 1e-9
            # what the fault leaves to see: sqrt(S_ii), or on a bare epoch |A[b, i]| / sqrt([(H^T H)^-1]_bb)
            visible, seen = s_ii > 1e-9, np.sqrt(np.maximum(s_ii, 1e-9))
            if bare.any():
                visible = np.where(bare, np.abs(a[-1]) > 1e-9, visible)
                seen = np.where(bare, np.abs(a[-1]) / np.sqrt(n_bb), seen)
            for axis in (0, 1):
                move[:, i, axis] = np.where(used[:, i] & visible, a[axis] / np.where(visible, seen, 1.0),
                                            np.where(used[:, i] & moves, np.inf, 0.0))
    return move, tested, bare


def _test_factor(used: np.ndarray, unknowns: int, bare: np.ndarray, alpha: float) -> np.ndarray:
    """Per epoch (n,): ``sqrt(chi2_isf(alpha, dof))``, the test's threshold in sigmas of the statistic it
    applies to :func:`fault_slopes`' moves (dof 1 on a bare epoch: the zero-bias test); 0 without a test."""
    dof = np.where(bare, 1, used.sum(axis=1) - unknowns)
    thresholds = np.array([0.0] + [chi2_threshold(d, alpha) for d in range(1, int(dof.max(initial=0)) + 1)])
    return np.sqrt(thresholds[np.maximum(dof, 0)])


def protection_level(anchors: np.ndarray, p: np.ndarray, used: np.ndarray, unknowns: int, sigma: float,
                     alpha: float, dz: np.ndarray | None = None, zero_bias: bool = False) -> np.ndarray:
    """A horizontal protection level per epoch (n,), RAIM's slope form (Brown 1992; Walter & Enge 1995) without
    their missed-detection margin: the largest horizontal error that one range fault can cause, to first order
    and noise-free, while the test statistic stays at its threshold,
    ``HPL = max_i |A[:2, i]| / sqrt(S_ii) * sigma * sqrt(chi2_isf(alpha, dof))`` (:func:`fault_slopes`). inf
    without redundancy, and where a range's fault moves the fix but leaves no residual (S_ii = 0). With noise a
    fault of that size still passes the test 30-50 % of the time (dof 6 to 1); the published HPL for a
    missed-detection rate of 1e-3 is 1.6-1.9x this one, which the limits it is held to (``--alert-limit``,
    ``--protection-limit``) were tuned with. ``zero_bias`` (calibrated ranges, a bias unknown): where no spare
    range is left (dof = 0: ILS-C on 3 ranges, S = 0) the bound is the zero-bias test's (``fault_slopes``),
    ``|A[:2, i]| / |A[b, i]| * sqrt([(H^T H)^-1]_bb) * sigma * sqrt(chi2_isf(alpha, 1))``. With spare ranges the
    residual test's bound alone: the smaller of the two (the fault passing both tests) is the one-fault bound,
    but the bias test sees one combination of the ranges (``A[b, :]``, entries of either sign) and the epochs it
    freed held more than one fault: on 6 and 8 anchors with 30 % NLOS it made 60 and 7 ILS-C fixes `ok` that
    had excluded a range, up to 1.42 and 1.53 m off (worst `ok` 0.99 -> 1.42, 0.61 -> 1.53 m)."""
    move, tested, bare = fault_slopes(anchors, p, used, unknowns, dz, zero_bias)
    worst = np.hypot(move[..., 0], move[..., 1]).max(axis=1, initial=0.0)
    hpl = np.full(len(worst), np.inf)  # the product only where it is a bound: inf * 0 (no dof) is no number
    np.multiply(worst, sigma * _test_factor(used, unknowns, bare, alpha), out=hpl, where=tested & np.isfinite(worst))
    return hpl


def add_fault_term(out: dict, anchors: np.ndarray, ranges: np.ndarray, p: np.ndarray, weights: np.ndarray,
                   unknowns: int, tuning: Tuning, dz: np.ndarray | None = None) -> None:
    """``out``'s ``sx``, ``sy`` (n,) with the range fault that a fix's test cannot tell from the noise, in place,
    on calibrated ranges (``calibrated_sigma_m`` set) where the fix has one spare range (dof = 1) or, with a bias
    unknown, none (ILS-C on 3 ranges: its zero-bias test): per axis, the largest move along it that one range's
    fault causes while adding one test sigma to the test's statistic's square root (the noise's own size: the
    statistic's mean is 1 per spare range), ``s_x^2 += (sigma_t max_i |A[x, i]| / sqrt(S_ii))^2`` (
    :func:`fault_slopes`; on a bare epoch the zero-bias test's slopes), so 3 sigma covers ``3 / sqrt(chi2_isf(
    alpha, dof))`` = 0.91 of each axis's protection level (:func:`protection_level`, per axis). One spare
    range passes a 0.3-0.6 m NLOS excess anywhere in a 3-anchor room (it moves the fix 0.4-0.7 m, beyond 3 x
    the noise's 0.14 m: 4.7-5.5 % of ILS's, ILS-C's and DSRM's `ok` fixes on 3 anchors with 20 % NLOS beyond 3
    sigma, docs/algorithms.md); with two spare ranges or more the test sees such faults (what stays beyond:
    4 corners with 25 % NLOS 4-6 %, two faults at once; 5 anchors with 20 % 1-7 %; 8 anchors (LIAS) 0-0.06 %)
    and the term would be the noise's size again or more, so they keep the noise's sigma. DS's and DSRM's slopes
    are least squares' at their fix, as their protection level's (their term 0.8-4x the one of their own
    first-order response). Epochs whose slopes are no bound (no test, a fault that leaves no statistic) keep
    theirs: they are not `ok` (:func:`verified`). The channels' term (channel_sigma.py) is added after, at the
    localize stage."""
    limits = tuning.integrity
    if limits.calibrated_sigma_m is None or not len(p):
        return
    used = _used(anchors, ranges, p, weights)[1]
    dof = used.sum(axis=1) - unknowns
    zero_bias = unknowns > anchors.shape[1]
    rows = np.flatnonzero((dof == 1) | (zero_bias & (dof == 0)))
    if not len(rows):
        return
    move, tested, _ = fault_slopes(anchors, p[rows], used[rows], unknowns, dz, zero_bias)
    bounded = tested & np.isfinite(move).all(axis=(1, 2))
    rows = rows[bounded]
    fault = np.abs(move[bounded]).max(axis=1) * limits.test_sigma(tuning.range_sigma_m)  # (n, 2): x, y
    out["sx"][rows] = np.hypot(out["sx"][rows], fault[:, 0])
    out["sy"][rows] = np.hypot(out["sy"][rows], fault[:, 1])


def _used(anchors: np.ndarray, ranges: np.ndarray, p: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(valid, used) (n, m): the ranges of epochs with a fix, and those the fix used (weight >= REJECT_WEIGHT)."""
    valid = np.isfinite(ranges) & np.isfinite(p[:, :anchors.shape[1]]).all(axis=1)[:, None]
    return valid, valid & (weights >= REJECT_WEIGHT)


def integrity(anchors: np.ndarray, ranges: np.ndarray, p: np.ndarray, weights: np.ndarray, unknowns: int,
              tuning: Tuning, bias: np.ndarray | None = None, dz: np.ndarray | None = None,
              box_anchors: np.ndarray | None = None, residuals: np.ndarray | None = None) -> np.ndarray:
    """Per epoch (n,): True where the fix p (n, >= 2) passes the integrity test of
    :mod:`uwbcli.algorithms.integrity`: the chi-square consistency of the post-fit residuals of the ranges
    used (robust weight >= REJECT_WEIGHT; dof = used - ``unknowns``; fewer used than the unknowns, or than
    ``MIN_RANGES`` (two ranges leave two mirror fixes), fails), and the position within the site box (of
    ``box_anchors``, default ``anchors``) and the common bias within its limit, and on calibrated ranges zero
    within its own sigma (:func:`~uwbcli.algorithms.integrity.zero_bias`). The final status also needs
    :func:`verified`. ``residuals``: :func:`range_residuals` of these arguments when the caller has them."""
    limits = tuning.integrity
    res = range_residuals(anchors, ranges, p, bias, dz) if residuals is None else residuals
    used = np.isfinite(res) & (weights >= REJECT_WEIGHT)
    enough = used.sum(axis=1) >= max(unknowns, MIN_RANGES)
    ok = consistent(res, used, unknowns, tuning.range_sigma_m, limits) & enough
    if bias is not None and limits.calibrated_sigma_m is not None:
        rows = np.flatnonzero(ok)  # the bias's variance: the last diagonal entry of (H^T W H)^-1 at the fix
        variance = fix_covariance(anchors, used[rows], np.nan_to_num(p[rows, :unknowns - 1]), 1.0, True, dz)
        ok[rows] = zero_bias(np.asarray(bias, dtype=float)[rows], variance[:, -1, -1], tuning.range_sigma_m, limits)
    box = site_box(anchors if box_anchors is None else box_anchors, limits)
    return ok & plausible(p[:, 0], p[:, 1], box, limits, common_bias=bias)


def verified(anchors: np.ndarray, ranges: np.ndarray, p: np.ndarray, weights: np.ndarray, unknowns: int,
             tuning: Tuning, dz: np.ndarray | None = None) -> np.ndarray:
    """Per epoch (n,): False where the ranges the fix used cannot vouch for it (RAIM, docs/algorithms.md):

    * it excluded k ranges (robust weight < REJECT_WEIGHT) and the ranges left over-determine it by fewer than
      k + 1 (to find k faults and still see one more takes 2 k + 1 spare ranges: with fewer, another choice
      of k ranges to exclude explains the epoch as well), or their protection level
      (:func:`protection_level`) is above ``alert_limit_m``;
    * it excluded none, used more than ``MIN_RANGES`` ranges (on calibrated ranges, ``MIN_RANGES`` or more),
      and their protection level is above ``protection_limit_m``: one range fault the consistency test cannot
      see may move it farther.

    * its epoch has three or four ranges (2D) and the fix lies beyond the line of two of the used anchors, on the
      far side from the others, by more than half the ambiguity distance (:func:`mirror_ambiguous`): a mirror
      that at most two faults in all explain;
    * its epoch has more ranges, it used four (2D), and its mirror explains the epoch with positive faults
      where the fix needs a range too short (:func:`short_exclusion_mirror`).

    Uncalibrated, a fix on three ranges that excluded nothing is not held to a protection level (one spare range
    at most, at the floor's sigma: it is 2-5 m nearly everywhere, and taken at a fix metres off it did not bound
    the error either). Calibrated (a test sigma 0.44x the floor's, and so its protection level) it is: its one
    spare range, or ILS-C's zero-bias test (``protection_level``'s ``zero_bias``), bounds it to 2 m over most
    of a 3-anchor room, and where it cannot (near the line of two anchors, the fix moving across it for the
    third's fault) one NLOS range took `ok` fixes 1-2 m off at a sigma of 0.14 m (docs/algorithms.md). Such a
    fix's sigma carries the fault its test cannot see (:func:`add_fault_term`); with it a higher limit keeps its
    sigmas honest but not its tail (3 m: ILS's `ok` > 1 m 1 -> 9 on 3 anchors with 20 % NLOS), so 2 m stays."""
    limits = tuning.integrity
    calibrated = limits.calibrated_sigma_m is not None
    zero_bias = calibrated and unknowns > anchors.shape[1]
    valid, used = _used(anchors, ranges, p, weights)
    excluded = (valid & ~used).sum(axis=1)
    n_used = used.sum(axis=1)
    dof = n_used - unknowns
    out = (excluded == 0) | (dof > excluded)
    held = ((dof > 0) | zero_bias) & ((n_used > MIN_RANGES) | (calibrated & (n_used >= MIN_RANGES)))
    rows = np.flatnonzero(out & ((excluded > 0) | held))
    if len(rows):
        hpl = protection_level(anchors, p[rows], used[rows], unknowns, limits.test_sigma(tuning.range_sigma_m),
                               limits.alpha, dz, zero_bias)
        out[rows] = hpl <= np.where(excluded[rows] > 0, limits.alert_limit_m, limits.protection_limit_m)
    if anchors.shape[1] == 2:
        few = np.flatnonzero(out & (valid.sum(axis=1) <= MIRROR_MAX_RANGES))  # a mirror of <= 2 faults in all
        out[few] = ~mirror_ambiguous(anchors, p[few], used[few], tuning)
        more = np.flatnonzero(out & (valid.sum(axis=1) > MIRROR_MAX_RANGES) & (n_used <= MIRROR_MAX_RANGES))
        if len(more):
            out[more] = ~short_exclusion_mirror(anchors, ranges[more], p[more], used[more], tuning, dz)
    return out


def short_exclusion_mirror(anchors: np.ndarray, ranges: np.ndarray, p: np.ndarray, used: np.ndarray,
                           tuning: Tuning, dz: np.ndarray | None = None) -> np.ndarray:
    """Per epoch (n,) of 2D fixes p (n, >= 2) that used at most ``MIRROR_MAX_RANGES`` of their ranges and
    excluded the others: True where every excluded range is too *short* at the fix (it says the tag is nearer
    its anchor) and the fix lies beyond the line of two used anchors, every other used anchor on the far side,
    by more than half the ambiguity distance (as :func:`mirror_ambiguous`), with every excluded range at most
    one range's consistency bound (``sigma_t sqrt(chi2_isf(alpha, 1))``) short at the mirror image. The fix
    explains the epoch with a negative fault (NLOS never shortens a range: only a stale value, a mis-surveyed
    anchor or a near-zero report does, and a near-zero range stays short at the mirror too); the mirror with
    positive (NLOS) faults on the two used ranges across the line and at most a positive one on each excluded
    range: two faults at once that the spare ranges cannot tell from one, as on a four-range epoch."""
    limits = tuning.integrity
    sigma = limits.test_sigma(tuning.range_sigma_m)
    valid = np.isfinite(ranges)
    excluded = valid & ~used
    residual = range_residuals(anchors[:, :2], ranges, p[:, :2], dz=dz)
    out = np.zeros(len(ranges), dtype=bool)
    rows = np.flatnonzero(excluded.any(axis=1) & np.where(excluded, residual < 0.0, True).all(axis=1))
    if len(rows) == 0:
        return out
    limit = 0.5 * max(AMBIGUITY_MIN_M, AMBIGUITY_SIGMAS * sigma)
    fit = sigma * float(np.sqrt(chi2_threshold(1, limits.alpha)))
    lines = _anchor_lines(np.ascontiguousarray(anchors[:, :2], dtype=float).tobytes(), len(anchors))
    t, length = lines[3], lines[4]
    normal = np.column_stack([-t[:, 1], t[:, 0]]) / length[:, None]  # (pairs, 2): side = normal . (xy - origin)
    for chunk in _mirror_chunks(rows, len(lines[0])):
        xy, u, r, ex = np.nan_to_num(p[chunk, :2]), used[chunk], ranges[chunk], excluded[chunk]
        side, beyond = _beyond_lines(xy, u, u.sum(axis=1), limit, *lines)
        mirror = xy[:, None, :] - 2.0 * side[..., None] * normal[None]  # (n, pairs, 2)
        h = distances(anchors[:, :2], mirror.reshape(-1, 2), dz).reshape(len(chunk), len(t), -1)
        fits = np.where(ex[:, None, :], r[:, None, :] - h >= -fit, True).all(axis=2)
        out[chunk] = (beyond & fits).any(axis=1)
    return out


def mirror_ambiguous(anchors: np.ndarray, p: np.ndarray, used: np.ndarray, tuning: Tuning) -> np.ndarray:
    """Per epoch (n,) of fixes p (n, >= 2) on the ``used`` ranges (n, m) of 2D ``anchors``: True where the fix
    lies beyond the line of two of the used anchors, on the far side from every other used anchor, by more than
    half the ambiguity distance (:func:`ambiguous`): its mirror image across that line is as far from those two
    anchors as the fix (slant ranges too: dz is unchanged) and nearer every other one, so the same ranges with
    a positive fault (NLOS, the common one) on each of the others explain it exactly as well. On three ranges
    that is one fault, which one spare range cannot see; on four, two at once, which two spare ranges cannot
    tell from the mirror either. A fix inside the used anchors' convex hull has no such line (only ranges too
    short, a rarer fault, would explain a mirror). Epochs with more used ranges than ``MIRROR_MAX_RANGES``
    (three faults at once or more) are not tested (False)."""
    limit = 0.5 * max(AMBIGUITY_MIN_M, AMBIGUITY_SIGMAS * tuning.integrity.test_sigma(tuning.range_sigma_m))
    lines = _anchor_lines(np.ascontiguousarray(anchors[:, :2], dtype=float).tobytes(), len(anchors))
    count = used.sum(axis=1)
    xy = np.nan_to_num(p[:, :2])
    out = (count >= MIN_RANGES) & (count <= MIRROR_MAX_RANGES)
    for rows in _mirror_chunks(np.flatnonzero(out), len(lines[0])):
        out[rows] = _beyond_lines(xy[rows], used[rows], count[rows], limit, *lines)[1].any(axis=1)
    return out


def _mirror_chunks(rows: np.ndarray, pairs: int) -> Iterator[np.ndarray]:
    """``rows`` a few at a time, so that the (rows, pairs) arrays of :func:`_beyond_lines` stay small."""
    step = max(1, _MIRROR_CHUNK // max(pairs, 1))
    for a in range(0, len(rows), step):
        yield rows[a:a + step]


def _beyond_lines(xy: np.ndarray, used: np.ndarray, count: np.ndarray, limit: float, pair_i: np.ndarray,
                  pair_j: np.ndarray, origin: np.ndarray, t: np.ndarray, length: np.ndarray, pos: np.ndarray,
                  neg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mirror_ambiguous`'s test of fixes xy (n, 2) on ``used`` (n, m) with the site's :func:`_anchor_lines`:
    the fixes' signed distances to every pair's line (n, pairs), and per pair whether both its anchors are used
    and every other used anchor is on the far side of its line from the fix (by more than ``limit``)."""
    side_fix = (t[:, 0] * (xy[:, 1:2] - origin[:, 1]) - t[:, 1] * (xy[:, 0:1] - origin[:, 0])) / length
    u = used.astype(np.int64)
    far = (side_fix < -limit) * (u @ pos) + (side_fix > limit) * (u @ neg)  # used others on the far side
    return side_fix, used[:, pair_i] & used[:, pair_j] & (far == (count - 2)[:, None])


@lru_cache(maxsize=16)
def _anchor_lines(xy: bytes, m: int) -> tuple[np.ndarray, ...]:
    """Per site (the anchors' (m, 2) coordinates as bytes), the line of every anchor pair i < j for
    :func:`mirror_ambiguous`: (i, j, a_i, t = a_j - a_i, its length (at least _EPS)) and which side of it every
    other anchor lies on, as (m, pairs) 0/1 tables: positive (pos) or negative (neg) cross product (an anchor on
    the line, or of the pair: neither)."""
    anchors = np.frombuffer(xy, dtype=float).reshape(m, 2)
    pairs = np.array(list(combinations(range(m), 2)), dtype=np.int64).reshape(-1, 2)
    pair_i, pair_j = pairs[:, 0], pairs[:, 1]
    origin, t = anchors[pair_i], anchors[pair_j] - anchors[pair_i]
    length = np.maximum(np.hypot(t[:, 0], t[:, 1]), _EPS)
    side = np.sign(t[:, 0:1] * (anchors[:, 1] - origin[:, 1:2]) - t[:, 1:2] * (anchors[:, 0] - origin[:, 0:1]))
    side[np.arange(len(pairs)), pair_i] = side[np.arange(len(pairs)), pair_j] = 0.0  # (pairs, m)
    return pair_i, pair_j, origin, t, length, (side > 0).T.astype(np.int64), (side < 0).T.astype(np.int64)


AMBIGUITY_SIGMAS = 4.0  # consensus: another passing candidate this many test sigmas away (at least ...)
AMBIGUITY_MIN_M = 1.0  # ... this many metres) makes the fix ambiguous: suspect. 4 floor sigmas (0.25 m): on
# calibrated ranges (a test sigma of 0.11 m) 0.5 m made the mirror test fail 10 % more of n3_clean's ILS fixes


def ambiguous(epoch: np.ndarray, cand_xy: np.ndarray, cost: np.ndarray, n: int, fix_xy: np.ndarray,
              tuning: Tuning) -> np.ndarray:
    """Per epoch (n,): True where a consensus candidate of that epoch (``epoch``, positions ``cand_xy``) with a
    finite cost (it passed the method's checks) lies farther than the ambiguity distance from the epoch's
    final fix ``fix_xy`` (n, 2): two different position sets of ranges agree, and nothing says which."""
    limit = max(AMBIGUITY_MIN_M, AMBIGUITY_SIGMAS * tuning.integrity.test_sigma(tuning.range_sigma_m))
    d = np.sqrt(((cand_xy[:, :2] - fix_xy[epoch, :2]) ** 2).sum(axis=1))
    far = np.isfinite(cost) & (d > limit)
    out = np.zeros(n, dtype=bool)
    out[epoch[far]] = True
    return out
