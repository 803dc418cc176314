"""A site: anchors by id, surveyed reference points, tag height (no I/O; ``uwbcli.io.site`` reads it)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from uwbcli.errors import UwbError
from uwbcli.model.record import FrozenRecord

if TYPE_CHECKING:  # numpy is imported lazily so that `uwb --help` stays fast
    import numpy as np


MAX_TAG_HEIGHT_M = 1e4  # a tag height's bound (m): `--tag-height` (cli.common.HEIGHT) and the API's tag_height


def check_tag_height(value: Any) -> float:
    """``value`` as a tag height (m): a finite real number within +-:data:`MAX_TAG_HEIGHT_M`, else a
    :class:`UwbError` (a nan or 1e9 height made every fix ``singular_geometry``, with numpy warnings)."""
    import math
    from numbers import Real

    height = float(value) if isinstance(value, Real) and not isinstance(value, bool) else math.nan
    if not abs(height) <= MAX_TAG_HEIGHT_M:  # nan, inf, not a number
        raise UwbError(f"{value!r} is not a height in metres (a finite number within +-{MAX_TAG_HEIGHT_M:g})",
                       field="--tag-height")
    return height


class Site(FrozenRecord):
    """Anchors by id (2 or 3 coordinates, metres), surveyed reference points, optional tag height."""

    anchors: dict[str, tuple[float, ...]]
    reference_points: dict[str, tuple[float, ...]]
    tag_height: float | None
    extra: dict[str, Any]  # documented free-text keys (e.g. "source")

    def __init__(self, anchors: dict[str, tuple[float, ...]],
                 reference_points: dict[str, tuple[float, ...]] | None = None, tag_height: float | None = None,
                 extra: dict[str, Any] | None = None) -> None:
        self._init(anchors=anchors, reference_points={} if reference_points is None else reference_points,
                   tag_height=tag_height, extra={} if extra is None else extra)

    @property
    def anchor_ids(self) -> list[str]:
        return list(self.anchors)

    @property
    def dim(self) -> int:
        """2 or 3: the dimension of every anchor coordinate."""
        return len(next(iter(self.anchors.values())))

    def anchor_array(self, ids: Iterable[str] | None = None) -> np.ndarray:
        """Anchor coordinates as an (m, dim) array, in the order of ``ids`` (default: site order)."""
        import numpy as np

        ids = self.anchor_ids if ids is None else list(ids)
        return np.array([self.anchors[a] for a in ids], dtype=float)

    def anchor_xy(self, ids: Iterable[str] | None = None) -> np.ndarray:
        """Horizontal anchor coordinates, (m, 2)."""
        return self.anchor_array(ids)[:, :2]

    # -- checks every stage makes against a site (one home for their messages) ---------------------------
    def resolve_tag_height(self, given: float | None = None, source: str | None = None) -> float | None:
        """The tag height to reduce 3D ranges with: ``given`` (``--tag-height``), else the site's; None for
        a 2D site. A 3D site with neither, a height given for a 2D site, or one that is not a finite number of
        metres within +-:data:`MAX_TAG_HEIGHT_M` (the CLI's and the API's one check), is a :class:`UwbError`."""
        if given is not None:
            check_tag_height(given)
        if self.dim == 3:
            h = given if given is not None else self.tag_height
            if h is None:
                raise UwbError("the site's anchors have z but no tag height is known: "
                               "add \"tag_height\" to the site file or pass --tag-height", source=source)
            return float(h)
        if given is not None:
            raise UwbError("a tag height needs anchors with z (the site's anchors are 2D)", field="--tag-height")
        return None

    def unknown_anchor(self, anchor: str, source: str | None = None) -> UwbError:
        """The error for a range to an anchor the site does not have (one epoch's view; ``source``: the log)."""
        return UwbError(f"a range to anchor {anchor!r}, which the site does not have "
                        f"(site anchors: {', '.join(self.anchor_ids)})", source=source)

    def check_anchor(self, anchor: str) -> None:
        """Raise :meth:`unknown_anchor` unless the site has ``anchor``."""
        if anchor not in self.anchors:
            raise self.unknown_anchor(anchor)

    def check_ranged_anchors(self, anchors: Iterable[str], ranges: np.ndarray, source: str | None = None) -> None:
        """:meth:`check_anchors` over the ``anchors`` (a table's columns) with a range in ``ranges`` (n, m)."""
        import numpy as np

        self.check_anchors([a for k, a in enumerate(anchors) if np.isfinite(ranges[:, k]).any()], source)

    def check_anchors(self, anchors: Iterable[str], source: str | None = None) -> None:
        """A whole log's view: raise a :class:`UwbError` naming every anchor of ``anchors`` (in order) that
        the site does not define."""
        unknown = [a for a in anchors if a not in self.anchors]
        if unknown:
            raise UwbError(f"the log has ranges to anchor(s) {', '.join(unknown)} that the site does not "
                           f"define (site anchors: {', '.join(self.anchor_ids)})", source=source)
