"""`uwb survey`: anchor positions from anchor-anchor ranges and walks, with uncertainty and a verdict.

1. Anchor-anchor ranges (:mod:`uwbcli.algorithms.survey.mds`): pair medians, classical MDS start, the frame
   (DecaRangeRTLS's, or aligned to the ``--fix`` anchors), least-squares refinement.
2. Walks (:mod:`uwbcli.algorithms.survey.joint`): anchors, the tag tracks and every channel's scale and bias
   (Eq. 2) in one sparse problem, the pair rows of step 1 included; anchors held at ``--fix`` coordinates.
3. The site: anchors (with heights when any is given), the survey's record under ``extra["survey"]``.

Heights are given (``--fix`` with z, ``--height``, ``--anchor-height``) or, for anchors without one on a 3D
site, estimated from the anchor-anchor ranges when the geometry shows them (anchors on two levels:
:mod:`uwbcli.algorithms.survey.heights`), else assumed at the given heights' mean. Anchors at about one height
cannot show their heights (the range's sensitivity to a height difference dz is dz / d, a few millimetres
here). Which of these happened is said in the warnings and in the site's ``survey.heights``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.progress import Progress, Work, work_of
from uwbcli.algorithms.survey import heights, joint, mds, observe
from uwbcli.errors import UwbError
from uwbcli.model import Site
from uwbcli.survey.inputs import SurveyInputs
from uwbcli.survey.walk import walk_data

PROGRESS_PAIRS = 2.0  # the anchor-anchor stage's weight in LM iterations of the joint fit (a few % of a walk's)


@dataclass
class SurveyOptions:
    fixed: dict[str, tuple[float, ...]] = field(default_factory=dict)
    heights: dict[str, float] = field(default_factory=dict)
    anchor_height: float | None = None
    tag_height: float | None = None
    pair_sigma_m: float = 0.1  # anchor-anchor noise when a pair has too few ranges to measure it
    pair_bias_m: float | None = None  # None: estimated when the pairs are redundant enough, else 0
    tuning: Tuning = field(default_factory=Tuning)
    scale_prior_sigma: float = 0.05  # selfcal's SCALE_PRIOR_SIGMA (Table 1: 0.007-0.051)
    site: Site | None = None  # reference points (and tag height) for point sessions
    use_walk: bool = True


@dataclass
class SurveyResult:
    site: Site
    rows: list[dict[str, Any]]  # the table: one row per anchor
    warnings: list[str]
    verdict: str
    record: dict[str, Any]  # what goes into the site's extra["survey"]


def _heights(ids: list[str], opts: SurveyOptions) -> tuple[np.ndarray | None, np.ndarray, str]:
    """The given heights (NaN where not given; None for a 2D site), which are given, and the note."""
    z = {a: c[2] for a, c in opts.fixed.items() if len(c) == 3}
    z.update(opts.heights)
    unknown = [a for a in z if a not in ids]
    if unknown:
        raise UwbError(f"--height names anchor(s) {', '.join(unknown)} that no log ranges to", field="--height")
    if not z and opts.anchor_height is None:
        return None, np.zeros(len(ids), dtype=bool), "none (a 2D site)"
    out = np.array([z.get(a, np.nan) for a in ids])
    if opts.anchor_height is not None:
        out = np.where(np.isfinite(out), out, opts.anchor_height)
    given = np.isfinite(out)
    return out, given, "given" if given.all() else "given for some, assumed for the others"


def _assume_heights(ids: list[str], z: np.ndarray, given: np.ndarray, warnings: list[str], why: str) -> np.ndarray:
    """Heights not given and not estimated: the given heights' mean (a warning names them)."""
    mean = float(np.mean(z[given]))
    missing = [a for a, g in zip(ids, given) if not g]
    warnings.append(f"heights of {', '.join(missing)} not given: assumed {mean:.3f} m (the given heights' mean; "
                    f"{why}; pass --height ID=Z)")
    return np.where(given, z, mean)


def _pair_stage(inp: SurveyInputs, ids: list[str], z: np.ndarray | None, opts: SurveyOptions,
                warnings: list[str]) -> tuple[mds.PairStats | None, dict[str, Any]]:
    aa = inp.anchor_ranges
    if not aa.ranges:
        return None, {}
    index = {a: k for k, a in enumerate(ids)}
    i = np.array([index[a] for a, _ in aa.pairs])
    j = np.array([index[b] for _, b in aa.pairs])
    stats = mds.pair_statistics(i, j, np.array(aa.ranges), opts.pair_sigma_m)
    few = stats.count < mds.MIN_NOISE_RANGES
    if few.any():
        warnings.append(f"{int(few.sum())} anchor pair(s) with fewer than {mds.MIN_NOISE_RANGES} ranges: their "
                        f"noise is taken as {opts.pair_sigma_m:g} m (--pair-sigma), not measured")
    info = {"reports": aa.reports, "ranges": len(aa.ranges), "pairs": {f"{ids[a]}-{ids[b]}": int(n) for a, b, n in
                                                                       zip(stats.i, stats.j, stats.count)}}
    return stats, info


def _frame_start(xy: np.ndarray, covered: np.ndarray, ids: list[str], opts: SurveyOptions,
                 warnings: list[str]) -> tuple[np.ndarray, np.ndarray, str, bool]:
    """Put the MDS coordinates in the frame; return them, the free mask (A, 2), the frame's name and whether
    the frame leaves a mirror image (2 or collinear fixed anchors: the verdict is then ``weak``)."""
    fixed_idx = np.array([k for k, a in enumerate(ids) if a in opts.fixed and covered[k]], dtype=int)
    free = np.ones((len(ids), 2), dtype=bool)
    free[list(k for k, a in enumerate(ids) if a in opts.fixed)] = False
    if len(fixed_idx) >= 2:
        target = np.array([opts.fixed[ids[k]][:2] for k in fixed_idx])
        reflect = len(fixed_idx) >= 3 and not observe.collinear(target)
        if not reflect:
            warnings.append("ambiguous reflection: the fixed anchors are 2 or collinear, so the mirror image of the "
                            "other anchors across their line fits as well (the unmirrored fit is kept)")
        out = xy.copy()
        out[covered] = mds.align(xy[covered], np.searchsorted(np.flatnonzero(covered), fixed_idx), target, reflect)
        for k in fixed_idx:
            out[k] = opts.fixed[ids[k]][:2]
        return out, free, "aligned to the fixed anchors", not reflect
    cov_idx = np.flatnonzero(covered)
    out = xy.copy()
    out[cov_idx] = mds.convention_frame(xy[cov_idx])
    free[cov_idx[0], :] = False  # the frame: first anchor at the origin, the second on +x
    free[cov_idx[1], 1] = False
    frame = f"DecaRangeRTLS ({ids[cov_idx[0]]} at the origin, {ids[cov_idx[1]]} on +x, {ids[cov_idx[2]]} at +y)"
    if len(fixed_idx) == 1:
        k = fixed_idx[0]
        out[cov_idx] += np.array(opts.fixed[ids[k]][:2]) - out[k]
        free[cov_idx[0], :] = free[cov_idx[1], 1] = False
        free[k] = False
        warnings.append(f"one fixed anchor ({ids[k]}): the frame is DecaRangeRTLS's rotation, moved to it")
        frame += f", translated to {ids[k]}"
    return out, free, frame, False


def survey(inp: SurveyInputs, opts: SurveyOptions, progress: Progress | None = None) -> SurveyResult:
    """The survey of ``inp`` (module text); ``progress``: ``(done, total, stage)`` as its stages run
    (:mod:`uwbcli.algorithms.progress`), ending at ``(total, total)``."""
    ids = inp.anchor_ids
    m = len(ids)
    warnings: list[str] = []
    walking = opts.use_walk and len(inp.walk) > 0
    work = work_of(progress).plan(
        ("anchor-anchor", PROGRESS_PAIRS if inp.anchor_ranges.ranges else 0.0),
        ("walk", joint.START_ROUNDS * joint.PROGRESS_TRACK + sum(w for _, w in joint.joint_steps()) if walking
         else 0.0))
    work.part("anchor-anchor")
    z, z_given, heights_note = _heights(ids, opts)
    if z is not None and not z_given.all():
        z = np.where(z_given, z, float(np.mean(z[z_given])))  # the start; estimated or assumed below
    dz2 = np.zeros((m, m)) if z is None else (z[:, None] - z[None, :]) ** 2
    stats, pair_info = _pair_stage(inp, ids, z, opts, warnings)
    xy = np.full((m, 2), np.nan)
    for a, c in opts.fixed.items():
        xy[ids.index(a)] = c[:2]
    free = np.array([[a not in opts.fixed] * 2 for a in ids])
    frame = "aligned to the fixed anchors"
    pair_bias = opts.pair_bias_m if opts.pair_bias_m is not None else 0.0
    fit_pair_bias = False
    ambiguous = False
    refined = None
    sigma_z: np.ndarray | None = None
    few_pairs = False  # too few pairs for the 3D fit of the heights
    if stats is not None:
        deg = observe.pair_degree(stats.i, stats.j, m)
        covered = deg >= 2
        n_cov = int(covered.sum())
        if n_cov < 3 or len(stats.d) < 2 * n_cov - 3:
            raise UwbError(f"too few anchor-anchor ranges: {len(stats.d)} pair(s) among {n_cov} anchor(s) with >= 2 "
                           f"pairs; placing {max(n_cov, 3)} anchors needs at least {max(2 * n_cov - 3, 3)} pairs "
                           f"(each anchor with >= 2)", source=", ".join(inp.sources) or None)
        flips = [ids[k] for k in np.flatnonzero(deg == 2) if ids[k] not in opts.fixed and n_cov > 3]
        if flips and not (opts.use_walk and len(inp.walk)):
            ambiguous = True
            warnings.append(f"ambiguous reflection: {', '.join(flips)} range(s) to only 2 anchors: the mirror "
                            "position across the line through those 2 fits as well")
        D = mds.distance_matrix(stats, m)
        H = np.sqrt(np.maximum((mds.shortest_paths(D) - pair_bias) ** 2 - dz2, 0.0))
        np.fill_diagonal(H, 0.0)
        sub = np.ix_(covered, covered)
        X, eig = mds.classical_mds(H[sub], 2)
        full = np.full((m, 2), np.nan)
        full[covered] = X
        start, free_aa, frame, mirrored = _frame_start(full, covered, ids, opts, warnings)
        ambiguous = ambiguous or mirrored
        free = free_aa
        xy = np.where(np.isnan(xy), start, xy)
        n_free = int(free[covered].sum())
        fit_pair_bias = opts.pair_bias_m is None and len(stats.d) - n_free >= 2
        if opts.pair_bias_m is None and not fit_pair_bias:
            warnings.append("the anchor-anchor ranges leave no redundancy for their bias: taken as 0 "
                            "(pass --pair-bias to give it)")
        refined = mds.refine(np.nan_to_num(xy), dz2, stats, free & covered[:, None], pair_bias, fit_pair_bias)
        if n_cov >= 4:
            fit, few_pairs = _height_stage(ids, xy, refined, z, z_given, free, D, covered, stats, fit_pair_bias,
                                           warnings)
            if fit is not None:
                refined, z, sigma_z = fit.refined, fit.refined.xy[:, 2].copy(), fit.sigma_z
                est = [a for a, g, c in zip(ids, z_given, covered) if c and not g]
                heights_note = (f"estimated for {', '.join(est)} from the anchor-anchor ranges (1-sigma <= "
                                f"{float(fit.sigma_z.max()):.3f} m), given for the others")
                z_given = z_given | covered
                dz2 = (z[:, None] - z[None, :]) ** 2
        xy[covered] = refined.xy[covered, :2]
        pair_bias = refined.bias
        if fit_pair_bias or opts.pair_bias_m is not None:  # (a bias taken as 0 would fail it on any real bias)
            ambiguous = _fit_test(ids, stats, covered, refined, warnings) or ambiguous
        if fit_pair_bias:  # (no 1-sigma for a bias taken as given: the key is left out, never NaN)
            pair_info["bias_sigma_m"] = refined.bias_sigma
        pair_info.update({"bias_m": refined.bias, "bias": "estimated" if fit_pair_bias else "given",
                          "rms_whitened": refined.rms_whitened,
                          "residual_rms_m": float(np.sqrt(np.mean(refined.residuals_m ** 2)))})
    if z is not None and not z_given.all():
        why = ("heights are estimated only from anchor-anchor ranges" if stats is None else
               f"{len(stats.d)} anchor-anchor pairs are too few for a 3D fit of the anchors" if few_pairs else
               "the anchor-anchor ranges need >= 3 given heights, not in a line, to set the vertical"
               if not heights.sets_vertical(xy[z_given & np.isfinite(xy).all(axis=1)]) else
               "the anchor-anchor ranges do not show them (anchors at about one height)")
        z = _assume_heights(ids, z, z_given, warnings, why)
        heights_note = "given for some, assumed for the others"
    cov = refined.cov[:, :2, :2] if refined is not None else np.full((m, 2, 2), np.nan)
    walk_info: dict[str, Any] = {}
    if walking:
        cov, xy, walk_info = _walk_stage(inp, ids, xy, free, z, stats, dz2, pair_bias, fit_pair_bias, opts,
                                         warnings, work.part("walk"))
        if walk_info.get("pair_bias_m") is not None and stats is not None:
            pair_info["bias_m"] = walk_info.pop("pair_bias_m")
    elif stats is None:
        raise UwbError("the log(s) hold no anchor-anchor ranges and --no-walk was given: nothing to survey from")
    missing = [a for a, p in zip(ids, xy) if not np.isfinite(p).all()]
    if missing:
        raise UwbError(f"anchor(s) {', '.join(missing)} cannot be placed: no anchor-anchor range to >= 2 others and "
                       "no walk that ranges to them (with >= 3 anchors at known coordinates)")
    result = _result(ids, xy, z, cov, free, opts, warnings, ambiguous, frame, heights_note, pair_info, walk_info,
                     sigma_z)
    work.finish()
    return result


def _height_stage(ids: list[str], xy: np.ndarray, refined: mds.Refined, z: np.ndarray | None,
                  z_given: np.ndarray, free: np.ndarray, D: np.ndarray, covered: np.ndarray, stats: mds.PairStats,
                  fit_pair_bias: bool, warnings: list[str]) -> tuple[heights.HeightFit | None, bool]:
    """The heights not given, from the anchor-anchor ranges when they show them (a 3D site, >= 3 given heights
    to set the vertical); on a 2D site, a warning when the ranges are not planar. The fit, or None when the
    heights stay as they are; and whether the pairs were too few for the 3D fit (fewer than its unknowns:
    then a 2D site's planarity is not tested, said in a warning)."""
    Dc = mds.shortest_paths(D)
    xy_h = np.where(np.isnan(xy), refined.xy, xy)
    if z is None:  # 2D: the 3D fit with the vertical set by 3 anchors at height 0, only to test planarity
        ref = np.zeros(len(ids), dtype=bool)
        ref[np.flatnonzero(covered)[:3]] = True
        if not heights.sets_vertical(xy_h[ref]):
            return None, False
        fit = heights.fit_heights(xy_h, np.zeros(len(ids)), ref, free, Dc, covered, stats, refined.bias,
                                  fit_pair_bias)
        if fit is None:
            warnings.append(f"planarity not tested: {len(stats.d)} anchor-anchor pairs are too few for a 3D fit of "
                            "the anchors (the 2D result is given; more pairs would test it)")
            return None, True
        dof = max(len(stats.d) - int((free & covered[:, None]).sum()) - int(fit_pair_bias), 1)
        if refined.chi2 - fit.refined.chi2 > max(25.0, dof) and fit.observable:
            off = heights.off_plane_rms(fit.refined.xy[covered])
            warnings.append(f"the anchor-anchor ranges are not planar (the anchors lie {off:.2f} m RMS off one "
                            "plane): give >= 3 anchors' heights (--height ID=Z) to estimate the others'")
        return None, False
    given = z_given & covered
    if given.all() or not heights.sets_vertical(xy_h[given]):
        return None, False
    fit = heights.fit_heights(xy_h, z, z_given, free, Dc, covered, stats, refined.bias, fit_pair_bias)
    if fit is None or not fit.observable:
        return None, fit is None
    if fit.mirror_ambiguous:
        warnings.append("ambiguous height reflection: the heights mirrored across the plane of the given anchors "
                        "fit as well (the ones nearer the given heights, then the lower, are kept); give one more "
                        "anchor's height off that plane")
    return fit, False


def _fit_test(ids: list[str], stats: mds.PairStats, covered: np.ndarray, refined: mds.Refined,
              warnings: list[str]) -> bool:
    """The goodness-of-fit test of the anchor-anchor pairs (:func:`~uwbcli.algorithms.survey.observe.misfit`):
    True (the verdict ``weak``) and a warning naming the worst anchor when the pairs do not fit one geometry."""
    limit = observe.misfit(refined.chi2, refined.dof)
    if limit is None:
        return False
    keep = np.ones(len(stats.d), dtype=bool)
    if len(refined.residuals_m) != len(stats.d):  # the 3D fit of the heights: the pairs among covered anchors
        keep = covered[stats.i] & covered[stats.j]
    sigma = stats.sigma[keep]
    J = refined.jacobian if refined.jacobian is not None else np.zeros((len(sigma), 0))
    k, gain, bias = observe.worst_anchor(stats.i[keep], stats.j[keep], refined.residuals_m / sigma, sigma, J,
                                         len(ids))
    warnings.append(f"the anchor-anchor ranges do not fit one geometry: chi-square {refined.chi2:.0f} for "
                    f"{refined.dof} degrees of freedom (limit {limit:.0f}, p = {observe.MISFIT_P:g}); most likely "
                    f"{ids[k]}: a bias of {bias:+.2f} m on its ranges alone explains {gain:.0f} of it (an antenna "
                    "delay, or NLOS pairs?): check that anchor")
    return True


def _require_moving_times(walk: Any) -> None:
    """A tag whose epochs all share one time gives the walk's motion model nothing to tie them by: the fit then
    places free anchors anywhere (a site written, exit 0, anchors metres off): refused in one line."""
    tags = np.asarray(walk.tags)
    for tag in dict.fromkeys(walk.tags):
        times = walk.t[tags == tag]
        if len(times) > 1 and np.ptp(times) == 0:
            raise UwbError(f"tag {tag}'s {len(times)} epochs all have the time t = {times[0]:g}: the walk needs "
                           "advancing times (one epoch per ranging round)")


def _walk_stage(inp: SurveyInputs, ids: list[str], xy: np.ndarray, free: np.ndarray, z: np.ndarray | None,
                stats: mds.PairStats | None, dz2: np.ndarray, pair_bias: float, fit_pair_bias: bool,
                opts: SurveyOptions, warnings: list[str], work: Work
                ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    _require_moving_times(inp.walk)
    data, channels, tag_h = walk_data(inp.walk, ids, z, opts.tag_height, opts.site)
    if not channels:  # (the fit below would fail on an empty set of channels)
        from uwbcli.algorithms.selfcal.options import MIN_CHANNEL_RANGES

        raise UwbError(f"the walk is too short: no tag-anchor channel has {MIN_CHANNEL_RANGES} ranges, what a "
                       f"channel's bias and scale need ({len(inp.walk)} epochs); record a longer walk")
    has = np.isfinite(xy).all(axis=1)
    if int(has.sum()) < 3 or observe.collinear(xy[has]):
        known = ", ".join(a for a, h in zip(ids, has) if h) or "none"
        why = f"known: {known} (collinear)" if int(has.sum()) >= 3 else f"known: {known}"
        raise UwbError(f"a walk alone needs >= 3 anchors at known coordinates, not collinear (--fix), or "
                       f"anchor-anchor ranges; {why}")
    tuning = opts.tuning
    work.plan(("start", sum(joint.start_weights(data, has))), ("joint fit", sum(w for _, w in joint.joint_steps())))
    start = joint.start_anchors(data, np.nan_to_num(xy, nan=0.0) if has.all() else np.where(has[:, None], xy, 0.0),
                                has, tuning, work=work.part("start"))
    if not np.isfinite(start).all():
        raise UwbError("the walk's start for some anchor failed (too few ranges to it)")
    try:
        res = joint.solve_joint(data, start, free, tuning, stats, dz2, pair_bias, fit_pair_bias,
                                scale_prior_sigma=opts.scale_prior_sigma, work=work.part("joint fit"))
    except np.linalg.LinAlgError as err:  # e.g. every epoch at one time, or a tag that never moved
        raise UwbError(f"the walk does not determine the fit ({err}): did the tag move, and do its times "
                       "advance?") from None
    warnings.extend(res.warnings)
    if not res.converged:
        warnings.append(f"the joint fit did not converge: {res.message}")
    info = {"epochs": int(len(data.t)), "tags": sorted(set(inp.walk.tags)), "channels": len(channels),
            "tag_height": tag_h, "range_residual_rms_m": res.residual_rms_m, "converged": res.converged,
            "channel_errors": {f"{g}-{a}": {"bias_m": float(b), "scale_factor_error": float(s)}
                               for (g, a), b, s in zip(channels, res.bias, res.scale)},
            "pair_bias_m": res.pair_bias if stats is not None else None}
    return res.cov, res.anchors_xy, info


def _result(ids: list[str], xy: np.ndarray, z: np.ndarray | None, cov: np.ndarray, free: np.ndarray,
            opts: SurveyOptions, warnings: list[str], ambiguous: bool, frame: str, heights_note: str,
            pair_info: dict[str, Any], walk_info: dict[str, Any], sigma_z: np.ndarray | None) -> SurveyResult:
    if observe.collinear(xy):
        warnings.append("the anchors are (nearly) collinear: positions across their line are weakly determined")
        ambiguous = True
    rows: list[dict[str, Any]] = []
    sigmas: list[float] = []
    for k, a in enumerate(ids):
        est = bool(free[k].any())
        major, minor, angle = observe.ellipse(cov[k]) if est else (0.0, 0.0, 0.0)
        if est:
            sigmas.append(major)
        rows.append({"anchor": a, "x": float(xy[k, 0]), "y": float(xy[k, 1]),
                     "z": None if z is None else float(z[k]),
                     "status": "fixed" if a in opts.fixed else ("frame" if not free[k].all() else "estimated"),
                     "sigma_major_m": major, "sigma_minor_m": minor, "angle_deg": angle,
                     "sigma_z_m": None if sigma_z is None else float(sigma_z[k])})
    v = observe.verdict(sigmas, warnings, ambiguous)
    record: dict[str, Any] = {"frame": frame, "heights": heights_note, "observability": v,
                              "anchors": {r["anchor"]: {k: r[k] for k in ("status", "sigma_major_m", "sigma_minor_m",
                                                                         "angle_deg", "sigma_z_m")
                                                             if r[k] is not None} for r in rows},
                              "warnings": list(warnings)}
    if pair_info:
        record["anchor_ranges"] = pair_info
    if walk_info:
        record["walk"] = walk_info
    anchors: dict[str, tuple[float, ...]] = {
        str(r["anchor"]): tuple(round(float(r[c]), 4) for c in (("x", "y") if z is None else ("x", "y", "z")))
        for r in rows}
    site = opts.site
    tag_h = walk_info.get("tag_height") if walk_info else None
    if tag_h is None and z is not None:
        tag_h = opts.tag_height if opts.tag_height is not None else (site.tag_height if site else None)
    refs = dict(site.reference_points) if site is not None and site.dim == (2 if z is None else 3) else {}
    out = Site(anchors=anchors, reference_points=refs, tag_height=tag_h if z is not None else None,
               extra={"source": "uwb survey", "survey": record})
    return SurveyResult(out, rows, warnings, v, record)
