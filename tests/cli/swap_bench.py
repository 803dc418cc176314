"""The bench half of the swap tests (test_swap_check, test_swap_diagonal): a swapped and a clean walk benched."""

from __future__ import annotations

import json
from pathlib import Path

from tests.conftest import run_uwb


def ok_fixes_swapped_and_clean(walks: Path, tmp_path: Path, algos: str, warning: str) -> dict[str, dict[str, int]]:
    """``uwb bench`` of ``walks``/swapped and ``walks``/clean (each walk.csv, site.json, truth.csv) with ``algos``:
    each must exit 0 with ``warning`` on stderr for the swapped walk only; the ``ok`` fixes per method of each."""
    counts = {}
    for name in ("swapped", "clean"):
        sim = walks / name
        done = run_uwb("bench", sim / "walk.csv", "--site", sim / "site.json", "--truth", sim / "truth.csv",
                       "--algo", algos, "--repeat", "1", "-q", "--json", tmp_path / f"{name}.json")
        assert done.returncode == 0, done.stderr
        assert (warning in done.stderr.decode()) == (name == "swapped")
        report = json.loads((tmp_path / f"{name}.json").read_text())
        counts[name] = {m["name"]: m["ok_fixes"] for m in report["methods"]}
    return counts
