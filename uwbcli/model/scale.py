"""Inputs in the wrong unit: ranges (or a tag height) far beyond what the site allows. ``uwb`` reads metres; a
log in millimetres or centimetres against a site in metres gives no fix or only ``no_convergence`` and nothing
else to say why. One home for the check, that localize, calibrate, bench and doctor make on the ranges they
read (warnings, not errors: a site file in another unit than the docs' is still the user's to fix).

The site's size is the diagonal of its anchors' bounding box (3D when the anchors have z) plus the tag height:
no tag inside the site, or near it, is further than that from an anchor. A real log's median range is a fraction of
it; a tag well outside still gives a few times it, and UWB's reach (100-300 m line of sight for a DW1000) over
the smallest sites (3-10 m) is 10-30 times it. :data:`RANGE_FACTOR` = 20 is above every real log tried, and
below what a unit mistake gives: centimetres make a median range about 30-100 times the size, millimetres
300-1000 times.

The other way (a site in mm or cm, the ranges in metres; or ranges in km) every range is 100-1000 times too short
to reach the anchors: a tag cannot be ``r_i`` from anchor i and ``r_j`` from anchor j when ``r_i + r_j`` is less
than the anchors' distance ``d_ij`` (the triangle inequality; a slant range only adds to it). The check is on the
pairs of anchors ranged in the same epoch, not the site's size (a tag on a large site ranges to its neighbours
only): the median of ``(r_i + r_j) / d_ij`` is 1 or more in a real log (noise and an NLOS range do not make it
less than ~0.9; a near-zero range of one anchor moves only its own pairs), and
:data:`SHORT_FACTOR` = 10 times less is a unit mistake: 0.01-0.02 for a site in cm, 0.001-0.002 for one in mm,
as for ranges in km (more for a tag far outside the site). Under 1/:data:`SITE_MM_FACTOR` (0.008) cm cannot be
(its value in metres would be under 0.8): mm; above it cm is the likelier (mm would put the tag far outside).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uwbcli.model.median import median

if TYPE_CHECKING:
    from collections.abc import Sequence

    import numpy as np

    from uwbcli.model.site import Site

RANGE_FACTOR = 20.0  # a median range above this many times the site's size: the ranges are in another unit
MM_FACTOR = 300.0  # ... above this many times: millimetres (cm below it)
MIN_SIZE_M = 1.0  # a site smaller than this (coincident anchors) is judged as 1 m
SHORT_FACTOR = 10.0  # the median anchor pair's two ranges summing to less than 1/this of their distance: units
SITE_MM_FACTOR = 125.0  # ... less than 1/this: a site in mm (or ranges in km): in cm its true value would be < 0.8
_MAX_PAIR_VALUES = 1 << 20  # the epochs judged: a sample of rows (evenly spaced) within this many pair values


def site_size(site: Site, tag_height: float | None = None) -> float:
    """The diagonal of the anchors' bounding box (m, 3D when the anchors have z: at least the largest
    anchor-anchor distance, and cheap on a 10,000-anchor site) plus ``tag_height`` (if any)."""
    import numpy as np

    xyz = site.anchor_array()
    return float(np.linalg.norm(xyz.max(axis=0) - xyz.min(axis=0))) + abs(tag_height or 0.0)


def range_unit_warning(site: Site, ranges: np.ndarray, tag_height: float | None = None,
                       source: str | None = None, anchors: Sequence[str] | None = None) -> str | None:
    """A warning when the median of the finite ``ranges`` (any shape, metres as read) is more than
    :data:`RANGE_FACTOR` times the site's size (:func:`site_size`), or when they are too short for the anchors'
    distances (:func:`short_range_warning`: ``ranges`` an (epochs, anchors) array, its columns ``anchors``,
    default the site's); None otherwise (or without a range)."""
    import numpy as np

    finite = ranges[np.isfinite(ranges)]
    if not finite.size:
        return None
    size = max(site_size(site, tag_height), MIN_SIZE_M)
    typical = median(finite)
    if typical <= RANGE_FACTOR * size:
        return short_range_warning(site, ranges, source, anchors)
    unit = "mm" if typical > MM_FACTOR * size else "cm"
    where = f"{source}: " if source else ""
    return (f"{where}the median range {typical:.6g} is {typical / size:.0f}x the site's size ({size:.3g} m): are the "
            f"ranges in {unit}? (uwb reads metres)")


def short_range_warning(site: Site, ranges: np.ndarray, source: str | None = None,
                        anchors: Sequence[str] | None = None) -> str | None:
    """A warning when the ranges are too short to reach the anchors (see the module): the median, over the epochs
    (rows of ``ranges``, columns ``anchors``, default the site's; anchors the site lacks left out) and the pairs of
    anchors both ranged in one, of ``(r_i + r_j) / d_ij`` is under 1/:data:`SHORT_FACTOR`; None otherwise (fewer
    than three such pairs: one epoch of two anchors is not judged)."""
    import numpy as np

    r = np.atleast_2d(np.asarray(ranges, dtype=float))
    ids = site.anchor_ids if anchors is None else list(anchors)
    if r.ndim != 2 or r.shape[1] != len(ids):
        return None
    keep = [j for j, a in enumerate(ids) if a in site.anchors and np.isfinite(r[:, j]).any()]
    if len(keep) < 2:
        return None
    xyz = site.anchor_array([ids[j] for j in keep])
    r = r[:, keep]
    i, j = np.triu_indices(len(keep), 1)
    d = np.linalg.norm(xyz[i] - xyz[j], axis=1)
    apart = d > 0
    i, j, d = i[apart], j[apart], d[apart]
    if not d.size:
        return None
    step = max(1, -(-len(r) * d.size // _MAX_PAIR_VALUES))
    ratios = (r[::step, i] + r[::step, j]) / d
    ratios = ratios[np.isfinite(ratios)]
    if ratios.size < 3:  # one epoch of two anchors: one pair, which one near-zero range (a glitch) could make short
        return None
    ratio = median(ratios)
    if ratio >= 1.0 / SHORT_FACTOR:
        return None
    unit = "mm, or the ranges in km" if ratio < 1.0 / SITE_MM_FACTOR else "cm"
    where = f"{source}: " if source else ""
    return (f"{where}the ranges are too short for the site: a pair of anchors' two ranges sum to {ratio:.3g} times "
            f"the anchors' distance (the median over the epochs and pairs; a tag anywhere makes it at least 1): is "
            f"the site in {unit}? (uwb reads metres)")


def tag_height_warning(site: Site, tag_height: float | None) -> str | None:
    """A warning when the tag height is above every anchor by more than the site's size (the anchors' extent,
    :func:`site_size` without the tag); None otherwise (a 2D site, or no height)."""
    if tag_height is None or site.dim != 3:
        return None
    top = float(site.anchor_array()[:, 2].max())
    size = max(site_size(site), MIN_SIZE_M)
    if tag_height - top <= size:
        return None
    return (f"the tag height {tag_height:.6g} m is {tag_height - top:.3g} m above the highest anchor ({top:.3g} m), "
            f"more than the site's size ({size:.3g} m): is it in cm or mm? (uwb reads metres; --tag-height or the "
            "site's tag_height)")


def scale_warnings(site: Site, ranges: np.ndarray, tag_height: float | None = None,
                   source: str | None = None, anchors: Sequence[str] | None = None) -> list[str]:
    """:func:`range_unit_warning` and :func:`tag_height_warning`, those that apply."""
    found = (range_unit_warning(site, ranges, tag_height, source, anchors), tag_height_warning(site, tag_height))
    return [w for w in found if w]


def position_unit_warning(site: Site, xy: np.ndarray, source: str | None = None, what: str = "truth") -> str | None:
    """A warning when the finite positions ``xy`` ((n, 2 or more), a truth file's) lie, by their median, more than
    :data:`RANGE_FACTOR` times the site's size from the centre of its anchors' bounding box, or spread over more
    than that (a truth file in mm or cm against a site in metres: an RMSE of kilometres and nothing else to say
    why); the unit named is the first (cm, mm) whose positions, converted, lie within the site's size of its
    centre. None otherwise."""
    import numpy as np

    p = np.asarray(xy, dtype=float)
    if p.ndim != 2 or p.shape[1] < 2:
        return None
    p = p[np.isfinite(p[:, :2]).all(axis=1), :2]
    if not len(p):
        return None
    box = site.anchor_array()[:, :2]
    centre = (box.max(axis=0) + box.min(axis=0)) / 2
    size = max(site_size(site), MIN_SIZE_M)

    def off(q: np.ndarray) -> float:
        return median(np.linalg.norm(q - centre, axis=1))

    far, spread = off(p), float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    if max(far, spread) <= RANGE_FACTOR * size:
        return None
    unit = next((f"are they in {u}?" for u, k in (("cm", 100.0), ("mm", 1000.0)) if off(p / k) <= size),
                "are they in the site's frame and unit?")
    where = f"{source}: " if source else ""
    return (f"{where}the {what} positions lie {far:.6g} m from the site's centre (the median) and spread over "
            f"{spread:.6g} m, for a site of {size:.3g} m: {unit} (uwb reads metres)")
