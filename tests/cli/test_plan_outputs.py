"""`uwb plan`'s outputs and degenerate inputs (hostile9 item 7, item 9's plan half, the plan Low line): before,
`-o -` put the summary text before the PNG bytes on stdout (a broken image), `--json - -o -` mixed JSON and PNG on
one stream, `-o m.png --json m.png` lost the JSON silently, anchors all at one point wrote "mean_m": NaN (not
JSON) with exit 0, and a one-row --candidates CSV was refused as "a path"."""

from __future__ import annotations

import json

from tests.conftest import SAMPLES, run_uwb

SITE = SAMPLES / "sim" / "site.json"


def one_error(proc, code: int = 1) -> str:
    err = proc.stderr.decode()
    assert proc.returncode == code and "Traceback" not in err, err
    return err.strip().splitlines()[-1]


def test_a_map_on_stdout_is_the_png_alone(tmp_path):
    p = run_uwb("plan", "--site", SITE, "--cell", "1", "-o", "-")
    assert p.returncode == 0, p.stderr.decode()
    assert p.stdout.startswith(b"\x89PNG\r\n\x1a\n") and b"position CRLB" in p.stderr


def test_two_outputs_at_one_place_are_refused(tmp_path):
    line = one_error(run_uwb("plan", "--site", SITE, "--cell", "1", "-o", "-", "--json", "-"), 2)
    assert line == "uwb: error: -o and --json both write to stdout: give them different places"
    m = tmp_path / "m.png"
    line = one_error(run_uwb("plan", "--site", SITE, "--cell", "1", "-o", m, "--json", tmp_path / "." / "m.png"), 2)
    assert "-o and --json both write to the file" in line and not m.exists()


def test_anchors_that_fix_no_point_are_an_error(tmp_path):
    site = tmp_path / "point.json"
    site.write_text(json.dumps({"anchors": {"A0": [1, 1], "A1": [1, 1], "A2": [1, 1]}}))
    out = tmp_path / "plan.json"
    line = one_error(run_uwb("plan", "--site", site, "--room", "10", "8", "--json", out))
    assert line.startswith("uwb: error: the anchors give a fix at none of the 1,280 points") and not out.exists()


def test_one_candidate_row_is_enough_and_a_trajectory_is_pointed_to_at(tmp_path):
    cand = tmp_path / "c.csv"
    cand.write_text("x,y\n5,9\n")
    out = tmp_path / "plan.json"
    p = run_uwb("plan", "--site", SITE, "--cell", "1", "--candidates", cand, "--json", out)
    assert p.returncode == 0, p.stderr.decode()
    assert [s["position"] for s in json.loads(out.read_text())["suggestions"]] == [[5.0, 9.0]]
    line = one_error(run_uwb("plan", "--site", SITE, "--candidates", SAMPLES / "sim" / "truth.csv"))
    assert line.endswith("this is a trajectory, not candidate positions (evaluate at it with --at)")


def test_a_map_suffix_that_names_no_image_format_is_refused_before_the_work(tmp_path):
    """`uwb plan --site lias.json --suggest 4 --bias per_channel -o map.txt` computed for 3.7 s, printed its whole
    report on stdout, then failed on the suffix (exit 1): a script reading stdout took the report for a result.
    The suffix is checked first (1.0 s here, the imports): one line, nothing on stdout, no file."""
    out = tmp_path / "map.txt"
    done = run_uwb("plan", "--site", SAMPLES / "sim" / "site.json", "--suggest", "1", "-o", out)
    assert done.returncode == 1 and done.stdout == b"" and not out.exists()
    assert done.stderr.decode().splitlines() == [
        f"uwb: error: {out}: cannot tell an image format from the suffix .txt (png, svg, pdf)"]
