"""`uwb survey` on a walk too short, or one whose epochs all share a time: one line (before, a numpy traceback:
"zero-size array to reduction operation minimum" for a walk of up to 10 epochs with every anchor fixed, and
"the normal matrix is not positive definite" for 100 epochs at one time)."""

from __future__ import annotations

from tests.conftest import SAMPLES, run_uwb

WALK = SAMPLES / "sim" / "walk.csv"
FIX = ["--fix", "A0=0,0", "--fix", "A1=10,0", "--fix", "A2=5,8", "-q"]


def one_error(proc) -> str:
    err = proc.stderr.decode()
    assert proc.returncode == 1 and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    return err.strip()


def test_a_walk_too_short_or_frozen_in_time_is_one_line(tmp_path):
    header, *rows = WALK.read_text().splitlines()
    short = tmp_path / "short.csv"
    short.write_text("\n".join([header] + rows[:10]) + "\n")
    assert one_error(run_uwb("survey", short, *FIX)) == (
        "uwb: error: the walk is too short: no tag-anchor channel has 20 ranges, what a channel's bias and scale "
        "need (10 epochs); record a longer walk")
    frozen = tmp_path / "frozen.csv"
    frozen.write_text("\n".join([header] + ["5," + r.split(",", 1)[1] for r in rows[:100]]) + "\n")
    assert one_error(run_uwb("survey", frozen, *FIX)).startswith("uwb: error: the walk does not determine the fit")
