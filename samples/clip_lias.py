"""Cut the shipped clips of the LIAS-CUHKSZ planar UWB dataset (MIT) out of shared/datasets.

dynamic: the first 20 s of the "fast" run (3 tags, 8 anchors, ~100 Hz per tag) with its mocap truth;
static: the first 60 lines (~0.6 s) of each of the 12 poses (36 reference points), for `uwb calibrate`.
The site gets the tags' height (0.97 m, the dataset README's mean tag z) so 3D ranges reduce to horizontal.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

TAG_HEIGHT = 0.97


def read_rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        return list(csv.reader(f))


def write_rows(path: Path, rows: list[list[str]]) -> None:
    with open(path, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)


def copy_site(source: Path, target: Path) -> None:
    """The dataset's site file with the tags' height."""
    site = json.loads(source.read_text())
    site["tag_height"] = TAG_HEIGHT
    target.write_text(json.dumps(site, indent=2) + "\n")


def main(datasets: Path, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    fast = datasets / "lias-dynamic-fast"
    copy_site(fast / "site.json", out / "site.json")
    rows = read_rows(fast / "ranges.csv")
    t0 = float(rows[1][0])
    keep = [rows[0]] + [r for r in rows[1:] if float(r[0]) < t0 + 20.0]
    write_rows(out / "dynamic-ranges.csv", keep)
    t_end = float(keep[-1][0])
    truth = read_rows(fast / "truth.csv")
    write_rows(out / "dynamic-truth.csv", [truth[0]] + [r for r in truth[1:] if float(r[0]) <= t_end])

    static = datasets / "lias-static"
    copy_site(static / "site.json", out / "static-site.json")
    srows = read_rows(static / "ranges.csv")
    per_pose: dict[str, int] = {}
    kept = [srows[0]]
    for r in srows[1:]:
        pose = r[2].split("_")[0]
        if per_pose.get(pose, 0) < 60 * 3:  # 60 lines x 3 tags
            per_pose[pose] = per_pose.get(pose, 0) + 1
            kept.append(r)
    write_rows(out / "static-ranges.csv", kept)
    (out / "LICENSE-LIAS-CUHKSZ").write_text((datasets / "LICENSE-LIAS-CUHKSZ").read_text())


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
