"""Small input mistakes that got a misleading message: stdin named for two inputs, an empty bag or MCAP (told
as a CSV without its header), a truth file in millimetres against a site in metres (an RMSE of kilometres and
nothing to say why)."""

from __future__ import annotations

import json

import pytest

from tests.conftest import SAMPLES, run_uwb
from uwbcli.errors import UwbError
from uwbcli.io.rangelog import read_range_log

SIM = SAMPLES / "sim"


def test_stdin_for_two_inputs_is_a_usage_error() -> None:
    site = (SIM / "site.json").read_bytes()
    for args in (("localize", "-", "--site", "-", "--algo", "ils"), ("doctor", "-", "--site", "-")):
        out = run_uwb(*args, input=site)
        assert out.returncode == 2
        assert out.stderr.decode().splitlines() == ["uwb: error: stdin (-) can be read only once: it is given "
                                                    "for two inputs"]


@pytest.mark.parametrize(("name", "what"), [("e.bag", "a ROS 1 bag"), ("e.MCAP", "an MCAP file"),
                                            ("e.db3", "a ROS 2 sqlite3 bag")])
def test_an_empty_binary_log_names_its_format(tmp_path, name, what) -> None:
    empty = tmp_path / name
    empty.write_bytes(b"")
    with pytest.raises(UwbError, match=f"^{empty}: empty file: expected {what}$"):
        list(read_range_log(str(empty)))


def test_an_empty_csv_still_asks_for_its_header(tmp_path) -> None:
    empty = tmp_path / "e.csv"
    empty.write_bytes(b"")
    with pytest.raises(UwbError, match="empty file: expected a header 't,tag"):
        list(read_range_log(str(empty)))


def test_a_truth_file_in_mm_is_named(tmp_path) -> None:
    lines = (SIM / "truth.csv").read_text().splitlines()
    header = lines[0].split(",")
    xy = [header.index("x"), header.index("y")]
    rows = [r.split(",") for r in lines[1:]]
    for r in rows:
        for j in xy:
            r[j] = f"{float(r[j]) * 1000:.1f}"
    mm = tmp_path / "truth_mm.csv"
    mm.write_text("\n".join([lines[0], *(",".join(r) for r in rows)]) + "\n")
    args = ("bench", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ils", "--repeat", "1", "--truth")
    out = run_uwb(*args, mm)
    assert out.returncode == 0, out.stderr
    warnings = [w for w in out.stderr.decode().splitlines() if "truth positions" in w]
    assert len(warnings) == 1 and warnings[0].startswith(f"uwb: warning: {mm}: the truth positions lie ")
    assert warnings[0].endswith("are they in mm? (uwb reads metres)")
    clean = run_uwb(*args, SIM / "truth.csv")
    assert clean.returncode == 0 and b"truth positions" not in clean.stderr


LIAS = SAMPLES / "lias"  # the real LIAS-CUHKSZ clip: its site.json has tag_height 0.97, the dataset's has none


@pytest.mark.parametrize("command", [
    ("localize", LIAS / "dynamic-ranges.csv", "--algo", "ils"),
    ("bench", LIAS / "dynamic-ranges.csv", "--truth", LIAS / "dynamic-truth.csv", "--algo", "ils"),
    ("doctor", LIAS / "dynamic-ranges.csv"),
    ("calibrate", "--from-walk", LIAS / "dynamic-ranges.csv"),
    ("plan",),
])
def test_a_3d_site_without_a_tag_height_is_named(tmp_path, command) -> None:
    """The LIAS dataset's site.json has anchors with z and no tag_height: every stage's one line named no file
    (`uwb: error: the site's anchors have z but no tag height is known ...`); it names the site file now."""
    doc = json.loads((LIAS / "site.json").read_text())
    del doc["tag_height"]
    site = tmp_path / "site.json"
    site.write_text(json.dumps(doc))
    done = run_uwb(*command, "--site", site)
    assert done.returncode == 1
    assert done.stderr.decode().splitlines() == [
        f"uwb: error: {site}: the site's anchors have z but no tag height is known: add \"tag_height\" to the site "
        "file or pass --tag-height"]


@pytest.mark.parametrize("command", [("localize", "--algo", "ils"), ("convert", "-o", "-"), ("doctor",)])
def test_a_track_given_as_a_range_log_is_named_a_track(tmp_path, command) -> None:
    """A CSV track where a range log belongs read its x, y, ... columns as anchors: `track.csv:2: status: 'ok' is
    not a number`, a line about a column no range log has. It says what the file is now."""
    track = tmp_path / "track.csv"
    made = run_uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ils", "-o", track)
    assert made.returncode == 0, made.stderr
    args = [command[0], track, *command[1:]] + ([] if command[0] == "convert" else ["--site", SIM / "site.json"])
    done = run_uwb(*args)
    assert done.returncode == 1 and done.stdout == b""
    assert done.stderr.decode().splitlines() == [
        f"uwb: error: {track}:1: a track (uwb localize's output: t,tag,x,y,...,status), not a range log: give the "
        "range log it was made from"]


def test_info_says_a_bench_mcap_is_not_a_range_log(tmp_path) -> None:
    """`uwb info report.mcap` (bench --mcap) said `mcap, 0 epochs, 0.000 s` over empty tables, exit 0, as if the
    log had lost its ranges; it says what the file is now."""
    report = tmp_path / "report.mcap"
    done = run_uwb("bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth", SIM / "truth.csv", "--algo",
                   "ils", "--repeat", "1", "--mcap", report)
    assert done.returncode == 0, done.stderr
    info = run_uwb("info", report)
    assert info.returncode == 0
    assert info.stdout.decode().splitlines()[:2] == [
        f"{report}: mcap, 0 epochs, 0.000 s",
        "  not a range log: a `uwb bench --mcap` file (every method's track and the truth, for Foxglove)"]
    # and for a script: --json says it too (its warnings were empty, the stage was the only hint)
    assert json.loads(run_uwb("info", report, "--json").stdout)["not_range_log"].startswith("a `uwb bench --mcap`")
    assert json.loads(run_uwb("info", SIM / "walk.mcap", "--json").stdout)["not_range_log"] is None


def test_convert_with_a_site_names_the_anchors_it_lacks(tmp_path) -> None:
    """`uwb convert walk.mcap --site S -o walk.csv` with S naming A2 "B2" (a typo, another site's file) kept A2's
    column after the site's without a word: the columns are kept (nothing the log holds is dropped), and said."""
    doc = json.loads((SIM / "site.json").read_text())
    doc["anchors"]["B2"] = doc["anchors"].pop("A2")
    site = tmp_path / "site.json"
    site.write_text(json.dumps(doc))
    done = run_uwb("convert", SIM / "walk.mcap", "--site", site, "-o", tmp_path / "walk.csv")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "walk.csv").read_text().splitlines()[0] == "t,tag,A0,A1,B2,A2"
    assert (f"uwb: warning: {SIM / 'walk.mcap'}: anchor A2 ranged but not in the site: kept, after the site's "
            "columns") in done.stderr.decode()
    (tmp_path / "logs").mkdir()
    done = run_uwb("convert", SIM / "walk.mcap", "--site", site, "-o", f"{tmp_path}/logs/", "--format", "csv")
    assert done.returncode == 0 and b"anchor A2 ranged but not in the site" in done.stderr, done.stderr
    done = run_uwb("convert", SIM / "walk.mcap", "--site", SIM / "site.json", "-o", tmp_path / "same.csv")
    assert done.returncode == 0 and b"warning" not in done.stderr
