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
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.model.site import Site

RANGE_FACTOR = 20.0  # a median range above this many times the site's size: the ranges are in another unit
MM_FACTOR = 300.0  # ... above this many times: millimetres (cm below it)
MIN_SIZE_M = 1.0  # a site smaller than this (coincident anchors) is judged as 1 m


def site_size(site: Site, tag_height: float | None = None) -> float:
    """The diagonal of the anchors' bounding box (m, 3D when the anchors have z: at least the largest
    anchor-anchor distance, and cheap on a 10,000-anchor site) plus ``tag_height`` (if any)."""
    import numpy as np

    xyz = site.anchor_array()
    return float(np.linalg.norm(xyz.max(axis=0) - xyz.min(axis=0))) + abs(tag_height or 0.0)


def range_unit_warning(site: Site, ranges: np.ndarray, tag_height: float | None = None,
                       source: str | None = None) -> str | None:
    """A warning when the median of the finite ``ranges`` (any shape, metres as read) is more than
    :data:`RANGE_FACTOR` times the site's size (:func:`site_size`); None otherwise (or without a range)."""
    import numpy as np

    finite = ranges[np.isfinite(ranges)]
    if not finite.size:
        return None
    size = max(site_size(site, tag_height), MIN_SIZE_M)
    median = float(np.median(finite))
    if median <= RANGE_FACTOR * size:
        return None
    unit = "mm" if median > MM_FACTOR * size else "cm"
    where = f"{source}: " if source else ""
    return (f"{where}the median range {median:.6g} is {median / size:.0f}x the site's size ({size:.3g} m): are the "
            f"ranges in {unit}? (uwb reads metres)")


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
                   source: str | None = None) -> list[str]:
    """:func:`range_unit_warning` and :func:`tag_height_warning`, those that apply."""
    found = (range_unit_warning(site, ranges, tag_height, source), tag_height_warning(site, tag_height))
    return [w for w in found if w]
