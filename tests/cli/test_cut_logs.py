"""Logs cut short (a crash, a copy in progress, a cut pipe) through the installed `uwb`: a CSV whose last line has
no line end is read with a warning (its last number may be cut: "7.323" read as "7.2", before without a word); an
MCAP cut before its first complete chunk says so (before: "the MCAP has no /uwb/ranges message")."""

from __future__ import annotations

from tests.conftest import SAMPLES, run_uwb

WALK = SAMPLES / "sim" / "walk.csv"
WALK_MCAP = SAMPLES / "sim" / "walk.mcap"
SITE = SAMPLES / "sim" / "site.json"
CUT_WARNING = "the last line has no line end: if the file was cut short"


def test_a_csv_cut_inside_its_last_number_is_read_with_a_warning(tmp_path):
    text = WALK.read_text()
    cut = tmp_path / "cut.csv"
    cut.write_text(text[:text.index("\n", 1200) - 2])  # "...,7.323" cut to "...,7.3"
    for args in (["localize", cut, "--site", SITE, "--algo", "ils", "-o", tmp_path / "t.csv"],
                 ["convert", cut, "-o", tmp_path / "c.mcap"],
                 ["bench", cut, "--site", SITE, "--truth", SAMPLES / "sim" / "truth.csv", "--algo", "ils"]):
        proc = run_uwb(*args)
        assert proc.returncode == 0, proc.stderr
        assert f"uwb: warning: {cut}: {CUT_WARNING}".encode() in proc.stderr, proc.stderr
    proc = run_uwb("localize", "-", "--site", SITE, "--algo", "ils", input=cut.read_bytes())
    assert proc.returncode == 0  # a pipe cannot be told (it is read once): no warning, no error
    proc = run_uwb("info", cut)
    assert CUT_WARNING.encode() in proc.stdout
    whole = run_uwb("localize", WALK, "--site", SITE, "--algo", "ils", "-o", tmp_path / "w.csv")
    assert whole.returncode == 0 and b"line end" not in whole.stderr


def test_an_mcap_cut_before_its_first_chunk_says_it_is_cut(tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(WALK_MCAP.read_bytes()[:len(WALK_MCAP.read_bytes()) // 2])  # inside its one chunk
    for args in (["localize", cut, "--site", SITE, "--algo", "ils", "-o", tmp_path / "t.csv"],
                 ["convert", cut, "-o", tmp_path / "c.csv"]):
        proc = run_uwb(*args)
        assert proc.returncode == 1, proc.stderr
        assert proc.stderr.decode().strip() == (f"uwb: error: {cut}: no epochs: the file is cut short (a crash or a "
                                                "cut pipe) before any complete chunk: no /uwb/ranges message could "
                                                "be read")
    assert not (tmp_path / "t.csv").exists() and not (tmp_path / "c.csv").exists()


def test_a_range_to_an_anchor_the_site_lacks_names_the_log(tmp_path):
    """With several logs the error said only "a range to anchor 'B9', which the site does not have": which log?"""
    odd = tmp_path / "odd.csv"
    odd.write_text(WALK.read_text().replace("t,tag,A0,A1,A2", "t,tag,A0,A1,B9", 1))
    runs = {"localize many": ["localize", WALK, odd, "--site", SITE, "--algo", "ils", "-o", f"{tmp_path}/out/"],
            "localize smooth": ["localize", odd, "--site", SITE, "--algo", "ekf-c", "--smooth"],
            "bench": ["bench", odd, "--site", SITE, "--truth", SAMPLES / "sim" / "truth.csv", "--algo", "ils"]}
    for what, args in runs.items():
        proc = run_uwb(*args)
        assert proc.returncode == 1, what
        errors = [ln for ln in proc.stderr.decode().splitlines() if ln.startswith("uwb: error:")]
        assert len(errors) == 1, (what, errors)  # several logs: among the others' lines (docs/many-logs.md)
        line = errors[0]
        assert line.startswith(f"uwb: error: {odd}: ") and ("'B9'" in line or "B9 that" in line), (what, line)


def test_a_ros2_bag_whose_metadata_is_not_yaml_is_one_line(tmp_path):
    """The YAML parser's message spans five lines (a caret under the column): the error is one line; a bag
    directory holding an .mcap is read from it instead, with that line as a warning (tests/io/test_rosbag_cut.py)."""
    import pytest

    pytest.importorskip("rosbags")
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "walk.db3").write_bytes((SAMPLES / "ros" / "walk_ros2.mcap").read_bytes())
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n"
                                       "  relative_file_paths: [walk.mcap]\n  topics_with_message_count: ]]]\n")
    proc = run_uwb("info", bag)
    assert proc.returncode == 1
    lines = proc.stderr.decode().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"uwb: error: {bag}: not a readable ROS bag: Could not load YAML")
    (bag / "walk.db3").rename(bag / "walk.mcap")
    proc = run_uwb("convert", bag, "-o", "-")
    assert proc.returncode == 0, proc.stderr
    [line] = proc.stderr.decode().strip().splitlines()[:-1]  # then convert's summary line
    assert line.startswith(f"uwb: warning: {bag}: the bag's metadata.yaml does not read (cut short?: Could not load "
                           "YAML") and line.endswith("): read its .mcap file(s) instead: walk.mcap"), line
    assert proc.stdout.decode().splitlines()[1:] == WALK.read_text().splitlines()[1:]


def test_every_anchor_the_site_lacks_is_named_as_bench_names_them(tmp_path):
    """A log ranging two anchors the site lacks: `uwb localize` (a file, a pipe) named only the first
    ("a range to anchor 'B7', which the site does not have"), `uwb bench` and `uwb calibrate` both; now each
    command names both, in the log's order (reported by the user review)."""
    odd = tmp_path / "odd.csv"
    odd.write_text(WALK.read_text().replace("t,tag,A0,A1,A2", "t,tag,A0,B7,B9", 1))
    expected = "the log has ranges to anchor(s) B7, B9 that the site does not define (site anchors: A0, A1, A2)"
    for args, stdin in ((["localize", odd], None), (["localize", "-"], odd.read_bytes()),
                        (["bench", odd, "--truth", SAMPLES / "sim" / "truth.csv"], None)):
        proc = run_uwb(*args, "--site", SITE, "--algo", "ils", input=stdin)
        assert proc.returncode == 1, args
        assert proc.stderr.decode().strip().endswith(expected), (args, proc.stderr.decode())
