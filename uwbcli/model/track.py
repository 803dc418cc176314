"""A whole track (localize output) in memory: per-column values in row order (no I/O; ``uwbcli.io.track``)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

from uwbcli.model.record import Record

TEXT_COLUMNS = ("tag", "status")


class Track(Record):
    """A whole track: per-column values in row order (numbers as float arrays; "tag", "status" as lists)."""

    columns: list[str]
    data: dict[str, Any]
    missing_channels: list[tuple[str, str]]
    notes: list[str]  # what the method wants the user to hear (one line each)

    def __init__(self, columns: list[str], data: dict[str, Any], missing_channels: list[tuple[str, str]] | None = None,
                 notes: list[str] | None = None) -> None:
        self.columns = columns
        self.data = data
        self.missing_channels = [] if missing_channels is None else missing_channels
        self.notes = [] if notes is None else notes

    def __len__(self) -> int:
        return len(self.data["t"]) if "t" in self.data else 0

    def rows(self) -> Iterator[dict[str, Any]]:
        for i in range(len(self)):
            yield {c: self.data[c][i] for c in self.columns}

    @classmethod
    def from_rows(cls, columns: list[str], rows: Iterable[dict[str, Any]]) -> Track:
        import numpy as np

        lists: dict[str, list] = {c: [] for c in columns}
        for row in rows:
            for c in columns:
                lists[c].append(row.get(c))
        data: dict[str, Any] = {}
        for c, values in lists.items():
            if c in TEXT_COLUMNS:
                data[c] = ["" if v is None else str(v) for v in values]
            else:
                data[c] = np.array([np.nan if v is None else float(v) for v in values], dtype=float)
        return cls(list(columns), data)
