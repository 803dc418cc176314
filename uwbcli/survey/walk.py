"""A survey's walks as one stacked problem: each tag's epochs in time order, one segment per tag, channels
(tag, anchor) with enough ranges, reference-point epochs at their surveyed positions."""

from __future__ import annotations

import numpy as np

from uwbcli.algorithms.selfcal.options import MIN_CHANNEL_RANGES
from uwbcli.algorithms.survey.joint import WalkData
from uwbcli.errors import UwbError
from uwbcli.model import RangeTable, Site

SEGMENT_GAP_S = 1.0  # the stacked time axis leaves this between segments (their motion rows are cut anyway)


def walk_data(table: RangeTable, ids: list[str], z: np.ndarray | None, tag_height: float | None,
              site: Site | None) -> tuple[WalkData, list[tuple[str, str]], float | None]:
    """The stacked walk, its channels (tag, anchor) and the tag height used (None on a 2D site)."""
    if z is not None:
        tag_height = tag_height if tag_height is not None else (site.tag_height if site else None)
        if tag_height is None:
            raise UwbError("the anchors have heights but the tag height is not known: pass --tag-height "
                           "(or --site with a tag_height)", field="--tag-height")
    points = sorted({p for p in table.points if p is not None})
    refs = site.reference_points if site is not None else {}
    unknown = [p for p in points if p not in refs]
    if unknown and site is not None:
        raise UwbError(f"point(s) {', '.join(unknown)} of the log are not reference points of the site "
                       f"(site points: {', '.join(refs) or 'none'})", field="--site")
    col = {a: k for k, a in enumerate(table.anchors)}
    channels: list[tuple[str, str]] = []
    blocks_t, blocks_r, blocks_known, breaks = [], [], [], []
    offset = 0.0
    n0 = 0
    tags = table.tag_ids()
    per_tag: list[tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]] = []
    for tag in tags:
        sub = table.select_tag(tag)
        order = np.argsort(sub.t, kind="stable")
        r = np.column_stack([sub.ranges[order, col[a]] if a in col else np.full(len(order), np.nan) for a in ids])
        usable = [a for k, a in enumerate(ids) if np.isfinite(r[:, k]).sum() >= MIN_CHANNEL_RANGES]
        known = np.array([refs[sub.points[k]][:2] if sub.points[k] in refs else (np.nan, np.nan) for k in order],
                         dtype=float).reshape(-1, 2)
        per_tag.append((sub.t[order], r, known, usable))
        channels.extend((tag, a) for a in usable)
    ch_index = {c: k for k, c in enumerate(channels)}
    for tag, (t, r, known, usable) in zip(tags, per_tag):
        block = np.full((len(t), len(channels)), np.nan)
        for a in usable:
            block[:, ch_index[(tag, a)]] = r[:, ids.index(a)]
        if n0:
            breaks.append(n0 - 1)
        blocks_t.append(t - t[0] + offset)
        blocks_r.append(block)
        blocks_known.append(known)
        offset = float(blocks_t[-1][-1]) + SEGMENT_GAP_S
        n0 += len(t)
    ch_anchor = np.array([ids.index(a) for _, a in channels], dtype=int)
    dz = np.zeros(len(channels)) if z is None else z[ch_anchor] - tag_height
    data = WalkData(np.concatenate(blocks_t), np.vstack(blocks_r), ch_anchor, dz, np.vstack(blocks_known),
                    np.array(breaks, dtype=int))
    return data, channels, tag_height if z is not None else None
