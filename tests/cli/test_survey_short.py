"""`uwb survey` on a walk too short, or one whose epochs all share a time: one line (before, a numpy traceback:
"zero-size array to reduction operation minimum" for a walk of up to 10 epochs with every anchor fixed, and
"the normal matrix is not positive definite" for 100 epochs at one time; with an anchor free, a site metres off and
exit 0)."""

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
    frozen_line = ("uwb: error: tag T0's 100 epochs all have the time t = 5: the walk needs advancing times (one "
                   "epoch per ranging round)")
    assert one_error(run_uwb("survey", frozen, *FIX)) == frozen_line
    # with anchors free the fit did not fail: it wrote a site with them metres off, exit 0 (LIAS, A1 and A4 free)
    lias_header, *lias_rows = (SAMPLES / "lias" / "dynamic-ranges.csv").read_text().splitlines()
    lias = tmp_path / "lias-frozen.csv"
    lias.write_text("\n".join([lias_header] + ["5," + r.split(",", 1)[1] for r in lias_rows[:500]]) + "\n")
    fixed = ["--fix", "A0=-3.4203,3.0053,1.0442", "--fix", "A2=3.6056,2.9795,1.0463", "--fix",
             "A3=3.6011,-0.0008,1.0422", "--anchor-height", "1.045", "--tag-height", "0.97", "-q"]
    line = one_error(run_uwb("survey", lias, *fixed, "-o", tmp_path / "s.json"))
    assert line.startswith("uwb: error: tag ") and "epochs all have the time t = 5: the walk needs advancing" in line
    assert not (tmp_path / "s.json").exists()
