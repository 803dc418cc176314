"""A site: anchors by id, surveyed reference points, tag height (no I/O; ``uwbcli.io.site`` reads it)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Iterable

if TYPE_CHECKING:  # numpy is imported lazily so that `uwb --help` stays fast
    import numpy as np


@dataclass(frozen=True)
class Site:
    """Anchors by id (2 or 3 coordinates, metres), surveyed reference points, optional tag height."""

    anchors: dict[str, tuple[float, ...]]
    reference_points: dict[str, tuple[float, ...]] = field(default_factory=dict)
    tag_height: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # documented free-text keys (e.g. "source")

    @property
    def anchor_ids(self) -> list[str]:
        return list(self.anchors)

    @property
    def dim(self) -> int:
        """2 or 3: the dimension of every anchor coordinate."""
        return len(next(iter(self.anchors.values())))

    def anchor_array(self, ids: Iterable[str] | None = None) -> "np.ndarray":
        """Anchor coordinates as an (m, dim) array, in the order of ``ids`` (default: site order)."""
        import numpy as np

        ids = self.anchor_ids if ids is None else list(ids)
        return np.array([self.anchors[a] for a in ids], dtype=float)

    def anchor_xy(self, ids: Iterable[str] | None = None) -> "np.ndarray":
        """Horizontal anchor coordinates, (m, 2)."""
        return self.anchor_array(ids)[:, :2]
