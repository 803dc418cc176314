"""Cramer-Rao bounds: the physical limit a method's RMSE is compared with (docs/algorithms.md).

Per epoch (a snapshot method): unit vectors ``u_i = (p - a_i) / |p - a_i|`` to the anchors that ranged at that
epoch, Fisher information ``J = sum_i h_i h_i^T / s_i^2`` and ``bound = sqrt(trace(position block of J^-1))``:

* ``bias="none"``: ``h_i = u_i`` (ranges calibrated, no bias unknown);
* ``bias="common"``: ``h_i = [u_i^T, 1]``, one common bias unknown (ILS-C, EKF-C, CKF-C);
* ``bias="per_channel"``: ``h_i = [u_i^T, e_i^T]``, one bias per anchor, which needs a prior
  (``bias_sigma_m``, added as ``1/bias_sigma^2`` on the bias block), else J is singular (EKF-EC); with
  ``scale_sigma`` also one scale-factor error per anchor, ``h_i = [u_i^T, e_i^T, d_i e_i^T]`` (selfcal's model).

With 3D anchors and a known tag height the position unknowns are x and y only and ``u_i`` is the horizontal part
of the 3D unit vector (the tag at ``tag_height``), which is the same as the horizontal ranges of the localize
pipeline with their larger noise. A geometry that cannot fix the unknowns (too few anchors, collinear) gives NaN.

For the constant-velocity filters, :func:`posterior_crlb` runs the posterior bound recursion of Tichavsky et
al. (1998), ``J_{k+1} = (Q + F J_k^-1 F^T)^-1 + H^T R^-1 H``, along the truth: a reference line valid only when
the truth follows the model; with ``smooth=True`` the fixed-interval (batch) bound of the same model. Which bound
belongs to which method: :func:`uwbcli.bench.bounds.own_model`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, get_args

from uwbcli.errors import UwbError

if TYPE_CHECKING:
    import numpy as np

BiasModel = Literal["none", "common", "per_channel"]  # which bias unknowns the bound has
BIAS_MODELS: tuple[str, ...] = get_args(BiasModel)


def _check_bias(bias: str) -> None:
    if bias not in BIAS_MODELS:
        raise ValueError(f"bias must be one of {BIAS_MODELS}, got {bias!r}")


def bias_model_for(method: str) -> BiasModel:
    """Which bias the method estimates: ``-c`` methods one common bias, ``-ec`` one per channel."""
    if method.endswith("-ec"):
        return "per_channel"
    if method.endswith("-c"):
        return "common"
    return "none"


def _measurement_rows(p_xy: np.ndarray, anchors: np.ndarray, tag_height: float | None) -> np.ndarray:
    """(n, m, 2): horizontal parts of the unit vectors from each anchor to each position."""
    import numpy as np

    p = np.asarray(p_xy, dtype=float)[:, None, :2]
    a = np.asarray(anchors, dtype=float)
    d = p - a[None, :, :2]
    dist = _distances(p_xy, anchors, tag_height)
    with np.errstate(invalid="ignore", divide="ignore"):
        return d / dist[:, :, None]


def _position_bound(J: np.ndarray) -> np.ndarray:
    """sqrt(J^-1[0,0] + J^-1[1,1]) for a stack of information matrices (n, k, k); NaN where singular."""
    import numpy as np

    n, k, _ = J.shape
    out = np.full(n, np.nan)
    finite = np.isfinite(J).all(axis=(1, 2))
    if not finite.any():
        return out
    Jf = J[finite]
    cond = np.linalg.cond(Jf)
    good = cond < 1e12
    idx = np.flatnonzero(finite)[good]
    if idx.size:
        inv = np.linalg.inv(J[idx])
        out[idx] = np.sqrt(np.maximum(inv[:, 0, 0] + inv[:, 1, 1], 0.0))
    return out


def crlb_epochs(p_xy: np.ndarray, anchors: np.ndarray, sigma_m: float | np.ndarray,
                bias: BiasModel = "none", *, tag_height: float | None = None, bias_sigma_m: float | None = None,
                scale_sigma: float | None = None, available: np.ndarray | None = None) -> np.ndarray:
    """The per-epoch bound (metres, horizontal RMS) at each truth position; see the module text.

    ``sigma_m``: one range sigma for every anchor, or one per anchor (m,). ``available`` (n, m) bool: the
    anchors that ranged at each epoch (default: all). ``scale_sigma`` (per-channel model only): a scale-factor
    error per channel too (``dr/ds_j = d_j``), with that prior.
    """
    import numpy as np

    _check_bias(bias)
    anchors = np.asarray(anchors, dtype=float)
    m = len(anchors)
    u = _measurement_rows(p_xy, anchors, tag_height)  # (n, m, 2)
    n = u.shape[0]
    w = 1.0 / np.broadcast_to(np.asarray(sigma_m, dtype=float), (m,)) ** 2  # (m,)
    w = np.broadcast_to(w, (n, m)).copy()
    if available is not None:
        w = np.where(np.asarray(available, dtype=bool), w, 0.0)
    u = np.where(np.isfinite(u), u, 0.0)
    if bias == "none":
        h = u
    elif bias == "common":
        h = np.concatenate([u, np.ones((n, m, 1))], axis=2)
    else:
        h = np.concatenate([u, np.broadcast_to(np.eye(m), (n, m, m))], axis=2)
        if scale_sigma is not None:
            d = np.nan_to_num(_distances(p_xy, anchors, tag_height))
            h = np.concatenate([h, np.eye(m)[None] * d[:, :, None]], axis=2)
    if scale_sigma is not None and bias != "per_channel":
        raise ValueError("scale unknowns need the per-channel bias model")
    J = np.einsum("nmi,nm,nmj->nij", h, w, h)
    if bias == "per_channel":
        if not bias_sigma_m or bias_sigma_m <= 0:
            raise UwbError("a per-channel bias bound needs a positive bias prior sigma")
        J[:, 2:2 + m, 2:2 + m] += np.eye(m) / bias_sigma_m ** 2
        if scale_sigma is not None:
            if scale_sigma <= 0:
                raise UwbError("a per-channel scale bound needs a positive scale prior sigma")
            J[:, 2 + m:, 2 + m:] += np.eye(m) / scale_sigma ** 2
    return _position_bound(J)


def rms(values: np.ndarray) -> float:
    """sqrt(mean(v^2)) over the finite values (the bound to compare with an RMSE); NaN if none."""
    import numpy as np

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v ** 2))) if v.size else float("nan")


def _distances(p_xy: np.ndarray, anchors: np.ndarray, tag_height: float | None) -> np.ndarray:
    """(n, m) distances from each position (the tag at ``tag_height`` with 3D anchors) to each anchor."""
    import numpy as np

    p = np.asarray(p_xy, dtype=float)[:, None, :2]
    a = np.asarray(anchors, dtype=float)
    sq = ((p - a[None, :, :2]) ** 2).sum(axis=2)
    if a.shape[1] == 3 and tag_height is not None:
        sq = sq + (tag_height - a[None, :, 2]) ** 2
    return np.sqrt(sq)


def posterior_crlb(t: np.ndarray, p_xy: np.ndarray, anchors: np.ndarray, sigma_m: float, bias: BiasModel = "none",
                   *, accel_psd: float, tag_height: float | None = None, position_sigma_m: float = 10.0,
                   velocity_sigma_mps: float = 1.0, bias_sigma_m: float = 0.5, bias_walk: float = 0.0,
                   scale_sigma: float | None = None, smooth: bool = False,
                   available: np.ndarray | None = None) -> np.ndarray:
    """Posterior CRLB of a constant-velocity filter (state x, vx, y, vy [, biases [, scales]]) along one tag's truth.

    Written in covariance form (the inverse of J): predict ``P = F P F^T + Q``, then the information of the
    ranges ``P = (P^-1 + H^T R^-1 H)^-1``. Returns the per-epoch horizontal bound (metres).

    ``scale_sigma`` (with ``bias="per_channel"``): one scale-factor error per channel too, range model
    ``(1 + s_j) d_j + B_j`` (selfcal's), prior N(0, scale_sigma^2), so ``dr/ds_j = d_j``. ``smooth``: the
    fixed-interval (smoother) bound, every range of the log informing every epoch: a Rauch-Tung-Striebel
    backward pass over the forward covariances, which for this linear-Gaussian model gives the diagonal blocks
    of the inverse of the whole log's information matrix (the bound of a batch estimator such as selfcal or
    an RTS smoother).
    """
    import numpy as np

    _check_bias(bias)
    if scale_sigma is not None and bias != "per_channel":
        raise ValueError("scale states need the per-channel bias model")
    anchors = np.asarray(anchors, dtype=float)
    m = len(anchors)
    nb = {"none": 0, "common": 1, "per_channel": m}[bias]
    ns = m if scale_sigma is not None else 0
    k = 4 + nb + ns
    u = _measurement_rows(p_xy, anchors, tag_height)
    n = len(u)
    H = np.zeros((n, m, k))
    H[:, :, 0] = u[:, :, 0]
    H[:, :, 2] = u[:, :, 1]
    if bias == "common":
        H[:, :, 4] = 1.0
    elif bias == "per_channel":
        H[:, :, 4:4 + m] = np.eye(m)
    if ns:
        H[:, :, 4 + m:] = np.eye(m)[None] * _distances(p_xy, anchors, tag_height)[:, :, None]
    ok = np.asarray(np.isfinite(H).all(axis=2), dtype=bool)
    if available is not None:
        ok &= np.asarray(available, dtype=bool)
    H = np.where(ok[:, :, None], H, 0.0)
    # information of each epoch's ranges: H^T R^-1 H
    info = np.einsum("nmi,nmj->nij", H, H) / sigma_m ** 2
    P = np.diag([position_sigma_m ** 2, velocity_sigma_mps ** 2] * 2 + [bias_sigma_m ** 2] * nb
                + [(scale_sigma or 0.0) ** 2] * ns)
    out = np.full(n, np.nan)
    eye = np.eye(k)
    t = np.asarray(t, dtype=float)
    filt = np.empty((n, k, k)) if smooth else None
    pred = np.empty((n, k, k)) if smooth else None
    trans = np.empty((n, k, k)) if smooth else None
    for i in range(n):
        F = eye
        if i:
            dt = max(float(t[i] - t[i - 1]), 0.0)
            F = eye.copy()
            F[0, 1] = F[2, 3] = dt
            P = F @ P @ F.T
            q = accel_psd * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
            P[0:2, 0:2] += q
            P[2:4, 2:4] += q
            if nb:
                P[4:4 + nb, 4:4 + nb] += bias_walk * dt * np.eye(nb)
        if smooth:
            pred[i], trans[i] = P, F  # type: ignore[index]
        P = np.linalg.inv(np.linalg.inv(P) + info[i])
        P = 0.5 * (P + P.T)
        if smooth:
            filt[i] = P  # type: ignore[index]
        out[i] = np.sqrt(P[0, 0] + P[2, 2])
    if smooth and n:
        Ps = filt[-1]  # type: ignore[index]
        for i in range(n - 2, -1, -1):
            G = filt[i] @ trans[i + 1].T @ np.linalg.inv(pred[i + 1])  # type: ignore[index]
            Ps = filt[i] + G @ (Ps - pred[i + 1]) @ G.T  # type: ignore[index]
            Ps = 0.5 * (Ps + Ps.T)
            out[i] = np.sqrt(max(Ps[0, 0] + Ps[2, 2], 0.0))
    return out
