"""Issue 17's targets for `uwb survey`, measured (docs/survey.md quotes the output).

1. Anchor-anchor ranges alone: 6 anchors in a 10 x 8 m room (``--layout corners``), 60 s of reports at 10 Hz,
   sigma 0.1 m, a common bias 0.05 m (estimated): anchor RMS error after a rigid alignment to the truth; and
   the heights of 8 anchors on two levels estimated from such reports with 3 (or 4) heights given.
2. A walk alone: the same room, 3 anchors fixed (A0, A1, A2), the other 3 unknown, a 5 min walk at 10 Hz
   (``uwb simulate`` defaults: the loop, Table 1's channel errors cycled, noise 0.1 m), and the same with
   bias-only channel errors (scale-factor errors 0). Beside each error: the survey's own 1-sigma
   (sqrt(mean trace) of the anchors' covariances), the bound the geometry and the unknowns allow.
3. The LIAS clips (samples/lias, /work/shared/datasets/lias-dynamic-*): A0, A2, A4 fixed, the other five from
   the walk, errors against the surveyed coordinates; beside them an oracle: each anchor fitted by Eq. 2
   (scale + bias) to its ranges at the TRUE tag positions (what the ranges allow with a perfect track).

    python benchmarks/survey.py [--seeds 8] [--walk-seeds 4]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.survey.mds import kabsch
from uwbcli.io.anchor_ranges import AnchorRangeLog
from uwbcli.io.rangelog import load_range_table
from uwbcli.io.site import read_site
from uwbcli.io.truth import read_truth_csv
from uwbcli.model import RangeTable
from uwbcli.simulate import Scenario, layout_anchors, simulate_walk
from uwbcli.survey import SurveyInputs, SurveyOptions, survey
from uwbcli.survey.simulated import AnchorRangeErrors, simulate_anchor_ranges

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ANCHORS = layout_anchors(6, "corners", (10.0, 8.0))
IDS = list(ANCHORS)
TRUTH = np.array([ANCHORS[a] for a in IDS])


def anchor_log(seed: int, duration: float = 60.0, anchors: dict | None = None) -> AnchorRangeLog:
    out = AnchorRangeLog()
    for t, ranges in simulate_anchor_ranges(anchors or ANCHORS, duration, 10.0, 0.0, AnchorRangeErrors(0.1, 0.05),
                                            seed):
        out.reports += 1
        for key, r in ranges.items():
            a, b = key.split("-")
            out.t.append(t)
            out.pairs.append((a, b))
            out.ranges.append(r)
    return out


def estimated(res) -> tuple[np.ndarray, np.ndarray]:
    xy = np.array([[r["x"], r["y"]] for r in res.rows])
    sig2 = np.array([r["sigma_major_m"] ** 2 + r["sigma_minor_m"] ** 2 for r in res.rows])
    return xy, sig2


def target_anchor_ranges(seeds: int) -> None:
    errs = []
    for seed in range(seeds):
        inp = SurveyInputs(anchor_log(seed), RangeTable.from_epochs([], IDS), IDS)
        xy, sig2 = estimated(survey(inp, SurveyOptions(use_walk=False)))
        R, t = kabsch(xy, TRUTH)
        e = xy @ R.T + t - TRUTH
        errs.append(float(np.sqrt(np.mean((e ** 2).sum(axis=1)))))
        pred = float(np.sqrt(np.mean(sig2)))
    print(f"| anchor-anchor ranges, 60 s at 10 Hz, sigma 0.1 m | {seeds} seeds | RMS after alignment mean "
          f"{np.mean(errs):.4f} m, worst {np.max(errs):.4f} m | survey 1-sigma {pred:.4f} m | target 0.03 m |")


def heights_two_levels(seeds: int) -> None:
    """8 anchors on two levels (2.4 and 0.4 m), 60 s of reports: the heights not given, estimated."""
    anchors = layout_anchors(8, "corners", (10.0, 8.0), 2.4, 2.0)
    ids = list(anchors)
    z = np.array([anchors[a][2] for a in ids])
    for given in (("A0", "A2", "A4"), ("A0", "A1", "A2", "A4")):
        errs, sig = [], []
        for seed in range(seeds):
            inp = SurveyInputs(anchor_log(seed, anchors=anchors), RangeTable.from_epochs([], ids), ids)
            res = survey(inp, SurveyOptions(use_walk=False, heights={a: anchors[a][2] for a in given}))
            free = np.array([a not in given for a in ids])
            est = np.array([r["z"] for r in res.rows])
            errs.append(float(np.sqrt(np.mean((est - z)[free] ** 2))))
            sig.append(max(r["sigma_z_m"] or 0.0 for r in res.rows))
        print(f"| heights, 8 anchors on two levels, 60 s at 10 Hz, sigma 0.1 m, {len(given)} heights given | {seeds} "
              f"seeds | height RMS mean {np.mean(errs):.4f} m, worst {np.max(errs):.4f} m | largest height 1-sigma "
              f"{np.mean(sig):.4f} m | (no target) |")


def target_walk(seeds: int, scale_errors: bool, loop: tuple[float, float, float, float] = (2.0, 1.52, 8.0, 5.52)
                ) -> None:
    errs, preds, secs = [], [], []
    fixed = {a: ANCHORS[a] for a in ("A0", "A1", "A2")}
    for seed in range(seeds):
        scn = Scenario(anchors=dict(ANCHORS), duration_s=300.0, loop=loop, seed=seed)
        scn.override_errors(noise=[0.1], scale_factor_error=None if scale_errors else [0.0])
        sim = simulate_walk(scn)
        inp = SurveyInputs(AnchorRangeLog(), RangeTable.from_epochs(sim.epochs, IDS), IDS)
        t0 = time.perf_counter()
        xy, sig2 = estimated(survey(inp, SurveyOptions(fixed=fixed, tuning=Tuning())))
        secs.append(time.perf_counter() - t0)
        e = np.linalg.norm(xy[3:] - TRUTH[3:], axis=1)
        errs.append(float(np.sqrt(np.mean(e ** 2))))
        preds.append(float(np.sqrt(np.mean(sig2[3:]))))
    label = "Table 1 errors (scale 0.5-5.5 %, bias 0.2-0.6 m)" if scale_errors else "bias-only errors (scale 0)"
    label += f", loop {loop[0]:g}-{loop[2]:g} x {loop[1]:g}-{loop[3]:g} m"
    print(f"| 5 min walk, 3 fixed + 3 unknown, {label} | {seeds} seeds | RMS mean {np.mean(errs):.4f} m, worst "
          f"{np.max(errs):.4f} m (per seed {', '.join(f'{v:.3f}' for v in errs)}) | survey 1-sigma "
          f"{np.mean(preds):.4f} m | target 0.05 m | {np.median(secs):.1f} s per survey |")


def oracle(table: RangeTable, truth_path: str, site, anchor: str) -> float:
    from scipy.optimize import least_squares

    tr = read_truth_csv(truth_path)
    a = site.anchor_array([anchor])[0]
    pts, rs = [], []
    for tag in table.tag_ids():
        sub = table.select_tag(tag)
        tt, xyz = tr.tracks[tag]
        p = np.column_stack([np.interp(sub.t, tt, xyz[:, k]) for k in range(3)])
        r = sub.ranges[:, sub.anchors.index(anchor)]
        ok = np.isfinite(r)
        pts.append(p[ok])
        rs.append(r[ok])
    P, r = np.vstack(pts), np.concatenate(rs)

    def f(x: np.ndarray) -> np.ndarray:
        return (1 + x[3]) * np.linalg.norm(P - np.array([x[0], x[1], a[2]]), axis=1) + x[2] - r

    sol = least_squares(f, [a[0] + 0.3, a[1] - 0.3, 0.0, 0.0])
    return float(np.hypot(*(sol.x[:2] - a[:2])))


def target_lias() -> None:
    clips = [("samples/lias (dynamic, 30 s, 2 tags)", os.path.join(ROOT, "samples/lias/dynamic-ranges.csv"),
              os.path.join(ROOT, "samples/lias/dynamic-truth.csv"), os.path.join(ROOT, "samples/lias/site.json"))]
    shared = os.path.join(os.path.dirname(ROOT), "shared", "datasets")
    for name in ("lias-dynamic-mid", "lias-dynamic-fast"):
        d = os.path.join(shared, name)
        if os.path.isdir(d):
            clips.append((f"{name} (60 s, 3 tags)", os.path.join(d, "ranges.csv"), os.path.join(d, "truth.csv"),
                          os.path.join(d, "site.json")))
    for label, ranges, truth, site_path in clips:
        site = read_site(site_path)
        fixed = {a: site.anchors[a] for a in ("A0", "A2", "A4")}
        table = load_range_table(ranges)
        inp = SurveyInputs(AnchorRangeLog(), table, site.anchor_ids)
        t0 = time.perf_counter()
        h = site.tag_height if site.tag_height is not None else float(np.mean(  # the tags' mean height
            np.concatenate([xyz[:, 2] for _, xyz in read_truth_csv(truth).tracks.values()])))
        res = survey(inp, SurveyOptions(fixed=fixed, tag_height=h))
        secs = time.perf_counter() - t0
        cells = []
        for r in res.rows:
            if r["anchor"] in fixed:
                continue
            err = float(np.hypot(r["x"] - site.anchors[r["anchor"]][0], r["y"] - site.anchors[r["anchor"]][1]))
            cells.append(f"{r['anchor']} {err:.3f} (1-sigma {r['sigma_major_m']:.2f}, oracle "
                         f"{oracle(table, truth, site, r['anchor']):.3f})")
        print(f"| {label}, A0 A2 A4 fixed | {'; '.join(cells)} | verdict {res.verdict} | {secs:.1f} s |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--walk-seeds", type=int, default=4)
    args = ap.parse_args()
    target_anchor_ranges(args.seeds)
    heights_two_levels(args.seeds)
    target_walk(args.walk_seeds, scale_errors=True)
    target_walk(args.walk_seeds, scale_errors=False)
    target_walk(args.walk_seeds, scale_errors=True, loop=(0.8, 0.8, 9.2, 7.2))  # a walk nearer the walls
    target_lias()


if __name__ == "__main__":
    main()
