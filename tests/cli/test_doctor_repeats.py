"""`uwb doctor` finds epochs that repeat the previous epoch's time (a logger that wrote every row twice, a clock
that did not advance); before, "nothing found" on a log whose 600 rows were each written twice."""

from __future__ import annotations

import json

from tests.conftest import SAMPLES, run_uwb

WALK = SAMPLES / "sim" / "walk.csv"
SITE = SAMPLES / "sim" / "site.json"


def test_doctor_finds_duplicated_rows(tmp_path):
    header, *rows = WALK.read_text().splitlines()
    doubled = tmp_path / "doubled.csv"
    doubled.write_text("\n".join([header] + [r for r in rows[:100] for _ in (0, 1)]) + "\n")
    proc = run_uwb("doctor", doubled, "--site", SITE, "--json", tmp_path / "d.json", "--strict")
    assert proc.returncode == 3, proc.stderr
    first_t = float(rows[0].split(",")[0])
    assert f"100 epoch(s) repeat the previous epoch's t (first at t={first_t:.3f})".encode() in proc.stdout
    findings = json.loads((tmp_path / "d.json").read_text())["findings"]
    assert [f["tag"] for f in findings if "repeat the previous epoch's t" in f["message"]] == ["T0"]
    plain = run_uwb("doctor", WALK, "--site", SITE)
    assert plain.returncode == 0 and b"repeat the previous" not in plain.stdout
