"""Site file (JSON): anchors by id, optional surveyed reference points, optional tag height.

    {"anchors": {"A0": [0.0, 0.0, 2.1], "A1": [9.2, 0.4, 2.1], "A2": [4.1, 7.6, 2.0]},
     "reference_points": {"P01": [1.0, 1.0, 0.9]},
     "tag_height": 0.9}
"""

from __future__ import annotations

import math
from typing import Any

from uwbcli.errors import UwbError
from uwbcli.io.jsonfile import read_json, write_json
from uwbcli.model import Site, check_id
from uwbcli.model.ids import listed

KNOWN_KEYS = {"anchors", "reference_points", "tag_height", "source", "description", "name", "frame_id", "survey",
              "metadata"}
RECORD_KEYS = {"survey"}  # objects kept as they are (`uwb survey`'s record: frame, uncertainty, verdict)
TEXT_KEYS = {"source", "description", "name", "frame_id"}


MAX_COORDINATE_M = 1e6  # metres: a site is a room or a building, not a continent


def _coordinates(value: Any, where: str, source: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) not in (2, 3):
        raise UwbError("must be a list of 2 or 3 numbers (metres)", source=source, field=where)
    coords = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise UwbError(f"coordinate {v!r} is not a finite number", source=source, field=where)
        coords.append(check_coordinate(float(v), source, where))
    return tuple(coords)


def check_coordinate(value: float, source: str, field: str, line: int | None = None) -> float:
    """A coordinate of the site's frame (an anchor, a reference point, a plan candidate, a path vertex): at most
    MAX_COORDINATE_M from the origin; else one error naming the file (and line) and field."""
    if abs(value) > MAX_COORDINATE_M:
        raise UwbError(f"coordinate {value!r} is out of range (|x| <= {MAX_COORDINATE_M:g} m)", source=source,
                       line=line, field=field)
    return value


def parse_site(doc: Any, source: str) -> Site:
    """Validate a decoded site document."""
    if not isinstance(doc, dict):
        raise UwbError("a site file must be a JSON object", source=source)
    unknown = sorted(set(doc) - KNOWN_KEYS)
    if unknown:
        raise UwbError(
            f"unknown key {unknown[0]!r} (known: anchors, reference_points, tag_height, "
            f"{', '.join(sorted(TEXT_KEYS | RECORD_KEYS | {'metadata'}))})",
            source=source,
        )
    anchors_doc = doc.get("anchors")
    if not isinstance(anchors_doc, dict):
        raise UwbError("'anchors' must be an object of id -> [x, y] or [x, y, z]", source=source, field="anchors")
    anchors: dict[str, tuple[float, ...]] = {}
    for anchor_id, value in anchors_doc.items():
        if not anchor_id.strip():
            raise UwbError("an anchor id is empty", source=source, field="anchors")
        check_id(anchor_id, "anchor", source=source, field="anchors")
        anchors[anchor_id] = _coordinates(value, f"anchors.{anchor_id}", source)
    if len(anchors) < 3:
        raise UwbError(f"needs at least 3 anchors, has {len(anchors)}", source=source, field="anchors")
    dims = {len(c) for c in anchors.values()}
    if len(dims) > 1:
        raise UwbError("anchors mix 2D and 3D coordinates; give all of them 2 or all 3", source=source, field="anchors")
    dim = dims.pop()

    points_doc = doc.get("reference_points", {})
    if not isinstance(points_doc, dict):
        raise UwbError("'reference_points' must be an object of id -> coordinates", source=source,
                       field="reference_points")
    points: dict[str, tuple[float, ...]] = {}
    for point_id, value in points_doc.items():
        check_id(point_id, "point", source=source, field="reference_points")
        where = f"reference_points.{point_id}"
        coords = _coordinates(value, where, source)
        if len(coords) != dim:
            raise UwbError(f"has {len(coords)} coordinates but the anchors have {dim}", source=source, field=where)
        points[point_id] = coords

    tag_height = doc.get("tag_height")
    if tag_height is not None:
        if isinstance(tag_height, bool) or not isinstance(tag_height, (int, float)) or not math.isfinite(tag_height) \
                or abs(tag_height) > MAX_COORDINATE_M:
            raise UwbError(f"{tag_height!r} is not a number (metres)", source=source, field="tag_height")
        tag_height = float(tag_height)
        if dim == 2:
            raise UwbError("a tag height needs anchors with z (3 coordinates)", source=source, field="tag_height")
    extra = {}
    for key in TEXT_KEYS & set(doc):
        if not isinstance(doc[key], str):
            raise UwbError("must be a string", source=source, field=key)
        extra[key] = doc[key]
    for key in RECORD_KEYS & set(doc):
        if not isinstance(doc[key], dict):
            raise UwbError("must be an object", source=source, field=key)
        extra[key] = doc[key]
    # "metadata" (what wrote the file, io/provenance.py) is accepted and not kept: a site written again gets its own
    return Site(anchors=anchors, reference_points=points, tag_height=tag_height, extra=extra)


COINCIDENT_M = 0.01  # anchors closer than this are at the same place
COLLINEAR_M = 0.05  # anchors within this of one line (2D) span no area


def geometry_warnings(site: Site) -> list[str]:
    """One line per geometry problem that leaves positions undetermined (the CLI warns; nothing raises):
    anchors at the same place (within :data:`COINCIDENT_M`), all anchors on one line in the plane (within
    :data:`COLLINEAR_M`). Linear in the anchor count."""
    import numpy as np

    ids = site.anchor_ids
    xyz = site.anchor_array()
    out: list[str] = []
    cells: dict[tuple[int, ...], list[str]] = {}
    for a, p in zip(ids, xyz):
        cells.setdefault(tuple(np.floor(p / COINCIDENT_M).astype(int).tolist()), []).append(a)
    same = [group for group in cells.values() if len(group) > 1]
    for group in same[:3]:
        out.append(f"anchors {listed(group, 6)} are at the same place (within {COINCIDENT_M} m): they add no geometry")
    distinct = len(cells)
    xy = xyz[:, :2] - xyz[:, :2].mean(axis=0)
    with np.errstate(all="ignore"):
        spread = np.linalg.svd(xy, compute_uv=False) / np.sqrt(max(len(ids), 1)) if len(ids) else np.zeros(2)
    across = float(spread[-1]) if len(spread) > 1 else 0.0
    if distinct < 3:
        out.append(f"the site's anchors stand at {distinct} distinct place(s): a 2D position needs 3 not on one line")
    elif across < COLLINEAR_M:
        out.append(f"anchors {listed(ids, 6)} are collinear (within {across:.3f} m of one line): positions across "
                   "the line are undetermined (expect no fixes, or mirror-image ones)")
    return out


def read_site(path: str) -> Site:
    """Read and validate a site file (a path or ``-``)."""
    doc, source = read_json(path)
    return parse_site(doc, source)


def read_site_for_ranges(path: str, tag_height: float | None) -> Site:
    """:func:`read_site` for a stage that reduces ranges with the tag height (``tag_height`` given, else the
    site's): checked now, by :meth:`Site.resolve_tag_height`, so that a 3D site without one is an error naming
    the site file, not a line naming no file from deep inside the run."""
    from uwbcli.io.streams import display_name

    site = read_site(path)
    site.resolve_tag_height(tag_height, display_name(path))
    return site


def site_to_dict(site: Site) -> dict[str, Any]:
    doc: dict[str, Any] = {"anchors": {k: list(v) for k, v in site.anchors.items()}}
    if site.reference_points:
        doc["reference_points"] = {k: list(v) for k, v in site.reference_points.items()}
    if site.tag_height is not None:
        doc["tag_height"] = site.tag_height
    doc.update(site.extra)
    return doc


def write_site(site: Site, path: str) -> None:
    """Write ``site``; one the reader's rules (:func:`parse_site`: coordinate limits, ids, ...) would refuse is
    not written (an error naming the field), so every site file uwb writes is one uwb can read."""
    from uwbcli.io.streams import display_name

    doc = site_to_dict(site)
    try:
        parse_site(doc, display_name(path))
    except UwbError as err:
        raise UwbError(f"not written: a site file uwb could not read ({err.message})", source=err.source,
                       field=err.field) from None
    write_json(doc, path, site=True)
