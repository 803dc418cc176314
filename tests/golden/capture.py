"""Capture the golden tracks (run once, before a change that must leave every track as it was).

    python tests/golden/capture.py     # writes tests/golden/tracks.npz
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.golden.cases import CASES, run_case  # noqa: E402


def main() -> None:
    arrays: dict[str, np.ndarray] = {}
    for name, args in CASES.items():
        track = run_case(args)
        for column, values in track.items():
            if column in ("t", "tag"):  # the input's own, as read
                continue
            if column == "status":
                arrays[f"{name}|{column}"] = np.array(values, dtype=str)
            else:
                arrays[f"{name}|{column}"] = np.array([np.nan if v is None else v for v in values], dtype=float)
        print(name, len(track["t"]), file=sys.stderr)
    np.savez_compressed(Path(__file__).with_name("tracks.npz"), **arrays)


if __name__ == "__main__":
    main()
