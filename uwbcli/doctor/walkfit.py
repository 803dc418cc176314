"""One fit of a whole walk against a site: every epoch's tag position, every channel's Eq. 2 error and
(optionally) one anchor's position, together (a small bundle adjustment).

A range of tag ``g`` to anchor ``j`` at epoch ``t`` is modelled as ``(1 + s_c) d_tj + b_c`` (Eq. 2, the channel
``c = (g, j)``'s scale-factor error and bias), ``d_tj`` the slant distance from the tag's position ``p_t`` (at the
tag height) to the anchor. The unknowns: ``p_t`` per epoch, ``s_c`` and ``b_c`` per channel (unless the
ranges are calibrated: then Eq. 2's errors are known to be removed and are not fitted) and, for the
mis-surveyed-anchor test, one anchor's horizontal position. The fit is Gauss-Newton (Levenberg-Marquardt
damped) with Huber weights at a fixed scale (IRLS), the per-epoch 2 x 2 blocks eliminated (Schur complement),
so one iteration costs O(epochs x anchors x globals^2). The channel terms carry a weak prior
(:data:`SCALE_PRIOR`, :data:`BIAS_PRIOR_M`) and a free anchor one of :data:`ANCHOR_PRIOR_M` around its
surveyed position, only to keep a degenerate walk (a static tag) solvable: the fitted position's covariance
then says that it is not determined.

The fit's cost is the Huber loss (2 rho, so r^2 for a small residual) divided by the scale squared: a
chi-square-like number; the difference of two fits' costs on the same ranges at the same scale is a
likelihood-ratio statistic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

HUBER_K = 1.5  # Huber's threshold, in units of the scale
SCALE_PRIOR = 0.1  # prior std of a channel's scale-factor error (Table 1: up to 0.05)
BIAS_PRIOR_M = 1.0  # prior std of a channel's bias around the log's common bias
ANCHOR_PRIOR_M = 10.0  # prior std of a free anchor around its surveyed position
FIT_EPOCHS = 1500  # epochs (evenly spread over the log) in a fit
MAX_ITERATIONS = 40
TOLERANCE = 1e-7  # relative cost change that ends the iterations


@dataclass
class WalkData:
    """What every fit of one log shares: the epochs kept (>= 3 ranges and a first fix), their slant ranges
    ``(n, m)`` (NaN: none), each range's channel index ``(n, m)``, the anchors' heights above the tag and the
    first fixes ``(n, 2)`` that start each fit."""

    ranges: np.ndarray
    channel: np.ndarray
    channels: int
    anchor_dz: np.ndarray
    start_xy: np.ndarray
    bias0: float
    channel_terms: bool  # False: calibrated ranges, Eq. 2's errors not fitted

    @classmethod
    def build(cls, tags: list[str], slant: np.ndarray, anchor_dz: np.ndarray | None, start_xy: np.ndarray,
              bias0: float, channel_terms: bool) -> WalkData:
        import numpy as np

        n, m = slant.shape
        tag_ids = list(dict.fromkeys(tags))
        tag_index = np.array([tag_ids.index(g) for g in tags], dtype=int) if n else np.zeros(0, dtype=int)
        ok = (np.isfinite(slant).sum(axis=1) >= 3) & np.isfinite(start_xy).all(axis=1)
        rows = np.flatnonzero(ok)
        if len(rows) > FIT_EPOCHS:
            rows = rows[np.unique(np.linspace(0, len(rows) - 1, FIT_EPOCHS).astype(int))]
        channel = tag_index[rows][:, None] * m + np.arange(m)[None, :]
        dz = np.zeros(m) if anchor_dz is None else np.asarray(anchor_dz, dtype=float)
        return cls(slant[rows], channel, len(tag_ids) * m, dz, start_xy[rows], bias0, channel_terms)

    @property
    def epochs(self) -> int:
        return len(self.ranges)


@dataclass
class WalkFit:
    """A fit's result: its cost (chi-square-like, see the module), the residuals ``(n, m)`` (NaN: no range),
    the channels' scale errors and biases, and the free anchor's fitted position and covariance (None when no
    anchor was free)."""

    cost: float
    residuals: np.ndarray
    scale_errors: np.ndarray
    biases: np.ndarray
    anchor_xy: np.ndarray | None = None
    anchor_cov: np.ndarray | None = None


def _huber(res: np.ndarray, scale: float) -> tuple[np.ndarray, float]:
    import numpy as np

    c = HUBER_K * scale
    a = np.abs(res)
    weights = np.where(a <= c, 1.0, c / np.maximum(a, 1e-300))
    loss = np.where(a <= c, a * a, 2 * c * a - c * c)
    return weights, float(loss.sum()) / (scale * scale)


def fit_walk(data: WalkData, anchors_xy: np.ndarray, scale: float, free: int | None = None) -> WalkFit:
    """The fit of ``data`` on ``anchors_xy`` ``(m, 2)`` (anchor ``free`` fitted as well), Huber-weighted at
    ``scale`` metres."""
    import numpy as np

    n, m = data.ranges.shape
    have = np.isfinite(data.ranges)
    r = np.where(have, data.ranges, 0.0)
    nc = data.channels if data.channel_terms else 0
    na = 2 if free is not None else 0
    g_count = na + 2 * nc
    prior = np.zeros(g_count)  # inverse prior variances, in the cost's units (metres^2 / prior^2)
    prior[:na] = scale * scale / ANCHOR_PRIOR_M ** 2
    prior[na:na + nc] = scale * scale / SCALE_PRIOR ** 2
    prior[na + nc:] = scale * scale / BIAS_PRIOR_M ** 2
    centre = np.zeros(g_count)
    if free is not None:
        centre[:2] = anchors_xy[free]
    centre[na + nc:] = data.bias0
    p = data.start_xy.copy()
    g = centre.copy()
    rows = np.arange(n)[:, None]

    def evaluate(p: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, ...]:
        a = anchors_xy.astype(float).copy()
        if free is not None:
            a[free] = g[:2]
        s = g[na:na + nc][data.channel] if nc else np.zeros((n, m))
        b = g[na + nc:][data.channel] if nc else np.full((n, m), data.bias0)
        diff = p[:, None, :] - a[None, :, :]
        d = np.sqrt((diff ** 2).sum(axis=2) + data.anchor_dz[None, :] ** 2)
        res = np.where(have, r - (1 + s) * d - b, 0.0)
        return res, d, diff / np.maximum(d, 1e-9)[:, :, None], 1 + s

    def total(res: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, float]:
        w, cost = _huber(res[have], scale)
        weights = np.zeros((n, m))
        weights[have] = w
        return weights, cost + float((prior * (g - centre) ** 2).sum()) / (scale * scale)

    res, d, u, k = evaluate(p, g)
    w, cost = total(res, g)
    lam = 1e-3
    cov_g = np.zeros((g_count, g_count))
    channel = data.channel

    def normal(w: np.ndarray, u: np.ndarray, d: np.ndarray, k: np.ndarray, res: np.ndarray
               ) -> tuple[np.ndarray, ...]:
        """The normal equations' blocks J^T W J and J^T W r: per epoch U_t (2, 2) and W_t (2, g), the globals'
        V (g, g), and the right-hand sides, from the Jacobian's sparsity. d pred / d p_t = k u (jp); a range
        depends on its channel's s_c (by d) and b_c (by 1) and, on the free anchor's row, on that anchor (by
        -jp): one global of each kind a range, each channel once an epoch."""
        jp = k[:, :, None] * u  # (n, m, 2)
        wjp = w[:, :, None] * jp
        wjp_t = wjp.transpose(0, 2, 1)
        u_blk = np.matmul(wjp_t, jp)  # "tja,tjb->tab": batched matmul (einsum unoptimised: 3-5x slower here)
        rp = np.matmul(wjp_t, res[:, :, None])[:, :, 0]  # "tja,tj->ta"
        w_blk = np.zeros((n, 2, g_count))
        v_blk = np.diag(prior)
        rg = np.zeros(g_count)
        if free is not None:  # the free anchor's 2 columns: -jp on its own range
            jf, wf = jp[:, free], wjp[:, free]
            w_blk[:, :, :2] = -wf[:, :, None] * jf[:, None, :]
            v_blk[:2, :2] += wf.T @ jf
            rg[:2] = -wf.T @ res[:, free]
        if nc:  # s_c by d, b_c by 1: a channel appears once an epoch, so assignment, not accumulation
            w_blk[rows, :, na + channel] = wjp * d[:, :, None]
            w_blk[rows, :, na + nc + channel] = wjp
            flat, wd = channel.ravel(), w * d
            sums = [np.bincount(flat, weights=x.ravel(), minlength=nc) for x in (wd * d, wd, w)]
            s_idx, b_idx = na + np.arange(nc), na + nc + np.arange(nc)
            v_blk[s_idx, s_idx] += sums[0]
            v_blk[s_idx, b_idx] += sums[1]
            v_blk[b_idx, s_idx] += sums[1]
            v_blk[b_idx, b_idx] += sums[2]
            rg[s_idx] = np.bincount(flat, weights=(wd * res).ravel(), minlength=nc)
            rg[b_idx] = np.bincount(flat, weights=(w * res).ravel(), minlength=nc)
            if free is not None:  # the anchor's cross terms with the channels of its range
                cf = channel[:, free]
                for a in range(2):
                    by_scale = np.bincount(cf, weights=-wf[:, a] * d[:, free], minlength=nc)
                    by_bias = np.bincount(cf, weights=-wf[:, a], minlength=nc)
                    v_blk[a, s_idx] = v_blk[s_idx, a] = by_scale
                    v_blk[a, b_idx] = v_blk[b_idx, a] = by_bias
        return u_blk, w_blk, v_blk, rp, rg

    for _ in range(MAX_ITERATIONS):
        u_blk, w_blk, v_blk, rp, rg = normal(w, u, d, k, res)
        rg -= prior * (g - centre)
        while True:
            ud = u_blk + lam * (np.eye(2)[None] * (u_blk[:, [0, 1], [0, 1]][:, :, None] + 1e-9))
            uinv = np.linalg.inv(ud)
            # U_t^-1 W_t (U_t symmetric, so is its inverse): the Schur complement V - sum_t W_t^T U_t^-1 W_t and its
            # right-hand side as products over (t, a) rows of contiguous (n, 2, g) arrays (BLAS, no copies)
            uinv_w = np.matmul(uinv, w_blk).reshape(2 * n, g_count)
            schur = v_blk + lam * np.diag(np.diag(v_blk)) - w_blk.reshape(2 * n, g_count).T @ uinv_w
            rhs = rg - uinv_w.T @ rp.reshape(2 * n)
            dg = np.linalg.solve(schur, rhs) if g_count else np.zeros(0)
            dp = np.matmul(uinv, (rp - w_blk @ dg)[:, :, None])[:, :, 0]  # "tab,tb->ta" of rp - "tag,g->ta"
            res2, d2, u2, k2 = evaluate(p + dp, g + dg)
            w2, cost2 = total(res2, g + dg)
            if cost2 <= cost or lam > 1e8:
                break
            lam *= 10.0
        if cost2 > cost:
            break
        done = cost - cost2 <= TOLERANCE * max(cost, 1.0)
        p, g, res, d, u, k, w, cost = p + dp, g + dg, res2, d2, u2, k2, w2, cost2
        lam = max(lam / 10.0, 1e-9)
        if done:
            break
    if g_count:  # the covariance of the globals (undamped), the per-epoch blocks eliminated
        u_blk, w_blk, v_blk, _, _ = normal(w, u, d, k, res)
        uinv_w = np.matmul(np.linalg.pinv(u_blk), w_blk).reshape(2 * n, g_count)
        schur = v_blk - w_blk.reshape(2 * n, g_count).T @ uinv_w
        cov_g = scale * scale * np.linalg.pinv(schur)
    residuals = np.where(have, res, np.nan)
    return WalkFit(cost, residuals, g[na:na + nc].copy(), g[na + nc:].copy(),
                   g[:2].copy() if free is not None else None, cov_g[:2, :2].copy() if free is not None else None)
