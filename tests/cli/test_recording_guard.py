"""Nothing recorded or written by the user is replaced by accident (docs/reliability.md, "Never overwrite the
user's data"): `uwb simulate -d DIR` refuses a folder that holds files it would write, and every command
refuses to write over a `uwb record` MCAP, each unless given --force; anything else at the path is replaced
as before. Real processes, real files: the recording is made by `uwb record` from a shipped capture."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import SAMPLES, examples, run_uwb
from uwbcli.io.recording_guard import MCAP_MAGIC, recording_stage

CAPTURE = SAMPLES / "captures" / "trek1000_tag_t0.txt"
WALK, SITE = SAMPLES / "sim" / "walk.csv", SAMPLES / "sim" / "site.json"
SIMULATED = ["site.json", "walk.mcap", "walk.csv", "truth.csv", "path.csv", "errors.json"]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """The bytes of a real recording (`uwb record --input CAPTURE -o rec.mcap`)."""
    out = tmp_path_factory.mktemp("rec") / "rec.mcap"
    r = run_uwb("record", "--input", CAPTURE, "-o", out, "-q", "--start", "1765584000")
    assert r.returncode == 0, r.stderr.decode()
    data = out.read_bytes()
    assert recording_stage(data[:16384]) == "record"
    return data


def _refused(r, name: str) -> None:
    lines = r.stderr.decode().splitlines()
    assert r.returncode == 1 and len(lines) == 1, r.stderr.decode()
    assert lines[0].startswith(f"uwb: error: {name} is a recording (uwb record, 20"), lines[0]
    assert lines[0].endswith("it is not replaced (use --force to replace it, or write elsewhere)"), lines[0]


@pytest.mark.parametrize("command", [
    ["convert", WALK],
    ["localize", WALK, "--site", SITE, "--algo", "ils"],
    ["simulate", "--duration", "1", "--log-format", "mcap"],
], ids=["convert", "localize", "simulate"])
def test_a_recording_is_not_replaced_without_force(command, recording, tmp_path):
    rec = tmp_path / "rec.mcap"
    rec.write_bytes(recording)
    _refused(run_uwb(*command, "-o", rec), str(rec))
    assert rec.read_bytes() == recording and os.listdir(tmp_path) == ["rec.mcap"]  # no .part left either
    r = run_uwb(*command, "-o", rec, "--force")
    assert r.returncode == 0, r.stderr.decode()
    assert recording_stage(rec.read_bytes()[:16384]) == command[0]  # replaced by what the command writes


def test_a_recording_behind_a_link_is_refused_and_a_track_is_replaced(recording, tmp_path):
    rec = tmp_path / "rec.mcap"
    rec.write_bytes(recording)
    (tmp_path / "link.mcap").symlink_to(rec)
    os.link(rec, tmp_path / "hard.mcap")
    for name in ("link.mcap", "hard.mcap"):
        _refused(run_uwb("convert", WALK, "-o", tmp_path / name), str(tmp_path / name))
    assert rec.read_bytes() == recording
    track = tmp_path / "track.mcap"  # an ordinary earlier output (stage localize): replaced as before
    for algo in ("ils", "ekf-c"):
        r = run_uwb("localize", WALK, "--site", SITE, "--algo", algo, "-o", track)
        assert r.returncode == 0, r.stderr.decode()
    assert b'"method": "ekf-c"' in track.read_bytes()[:4096]  # the second run's


def test_a_command_without_force_refuses_before_its_work(recording, tmp_path):
    """bench has no --force: its --mcap over a recording is refused before the methods run, "write elsewhere"."""
    rec = tmp_path / "rec.mcap"
    rec.write_bytes(recording)
    r = run_uwb("bench", WALK, "--site", SITE, "--truth", SAMPLES / "sim" / "truth.csv", "--algo", "ils",
                "--mcap", rec)
    assert r.returncode == 1 and r.stderr.decode().splitlines() == [
        f"uwb: error: {rec} is a recording (uwb record, {_mtime(rec)}); it is not replaced (write elsewhere)"]
    assert rec.read_bytes() == recording


def _mtime(path: Path) -> str:
    import time

    return time.strftime("%Y-%m-%d %H:%M", time.localtime(path.stat().st_mtime))


@pytest.mark.parametrize("head", [
    b"",
    b"t,tag,x,y,status\n1,T0,2,3,ok\n",  # a track (a CSV range log is refused: test_convert_and_simulate_...)
    bytes(range(256)) * 8,
    b"\x89MCAP0\r\n",  # the magic alone
    b"\x89MCAP0\r\n\x01\xff\xff\xff\xff\xff\xff\xff\x7f",  # a header claiming 2^63 bytes
    b"\x89MCAP0\r\n\x0c\x20\x00\x00\x00\x00\x00\x00\x00\xff\xff\xff\xff",  # a metadata name of 4 GiB
], ids=["empty", "track-csv", "binary", "magic", "huge-header", "huge-name"])
def test_an_odd_file_at_the_output_is_replaced_as_before(head, tmp_path):
    out = tmp_path / "out.mcap"
    out.write_bytes(head)
    r = run_uwb("convert", WALK, "-o", out)
    assert r.returncode == 0, r.stderr.decode()
    assert recording_stage(out.read_bytes()[:16384]) == "convert"


def test_many_outputs_are_all_checked_before_any_is_written(recording, tmp_path):
    """-o DIR/: a recording among the outputs is refused before any log is converted; --force (carried to the
    worker processes of --jobs 2) replaces it."""
    other = tmp_path / "other.csv"
    other.write_bytes(WALK.read_bytes())
    out = tmp_path / "out"
    out.mkdir()
    (out / "walk.mcap").write_bytes(recording)
    args = ["convert", WALK, other, "--format", "mcap", "-o", f"{out}/"]
    _refused(run_uwb(*args), str(out / "walk.mcap"))
    assert os.listdir(out) == ["walk.mcap"] and (out / "walk.mcap").read_bytes() == recording
    r = run_uwb(*args, "--jobs", "2", "--force")
    assert r.returncode == 0, r.stderr.decode()
    assert sorted(os.listdir(out)) == ["other.mcap", "walk.mcap"]
    assert recording_stage((out / "walk.mcap").read_bytes()[:16384]) == "convert"


def test_simulate_refuses_a_folder_with_the_users_files(tmp_path):
    site = tmp_path / "site.json"
    site.write_text('{"anchors": {"A0": [0, 0]}}\n')  # the user's own site, not a simulated one
    r = run_uwb("simulate", "-d", tmp_path, "--duration", "1")
    lines = r.stderr.decode().splitlines()
    assert r.returncode == 1 and len(lines) == 1, r.stderr.decode()
    assert lines[0].startswith(f"uwb: error: {site}: exists (uwb simulate writes site.json, walk.mcap, ")
    assert lines[0].endswith("pass --force to overwrite them, or choose another -d")
    assert os.listdir(tmp_path) == ["site.json"] and site.read_text() == '{"anchors": {"A0": [0, 0]}}\n'
    # the first file it would write that is there is named: here the log, of a calibration run too
    (tmp_path / "calibration.csv").write_text("t,tag,A0\n")
    site.unlink()
    r = run_uwb("simulate", "-d", tmp_path, "--mode", "calibration", "--log-format", "csv")
    assert r.returncode == 1 and f"{tmp_path / 'calibration.csv'}: exists" in r.stderr.decode()
    r = run_uwb("simulate", "-d", tmp_path, "--duration", "1", "--force")
    assert r.returncode == 0, r.stderr.decode()
    assert sorted(os.listdir(tmp_path)) == sorted(SIMULATED + ["calibration.csv"])
    assert '"A1"' in site.read_text()  # replaced by the simulated site


def test_simulate_into_its_own_earlier_folder_needs_force(tmp_path: Path):
    d = tmp_path / "sim"
    assert run_uwb("simulate", "-d", d, "--duration", "1", "--anchor-ranges", "0.1").returncode == 0
    before = {name: (d / name).read_bytes() for name in os.listdir(d)}
    r = run_uwb("simulate", "-d", d, "--duration", "1", "--seed", "5")
    assert r.returncode == 1 and f"{d / 'site.json'}: exists" in r.stderr.decode()
    assert {name: (d / name).read_bytes() for name in os.listdir(d)} == before
    r = run_uwb("simulate", "-d", d, "--duration", "1", "--seed", "5", "--force")
    assert r.returncode == 0, r.stderr.decode()
    assert (d / "walk.csv").read_bytes() != before["walk.csv"]


def test_a_recording_cut_anywhere_is_read_as_far_as_it_goes(recording):
    """The first bytes only, never an error: a cut before the stage's value is not (yet) a recording, any cut
    after it is one (a recording cut short by a crash is still a recording)."""
    stages = [recording_stage(recording[:n]) for n in range(1200)]
    first = stages.index("record")
    assert set(stages[:first]) == {None} and set(stages[first:]) == {"record"}
    assert recording[:first].endswith(b"stage\x06\x00\x00\x00record")


@given(tail=st.binary(max_size=300), at=st.integers(0, 700), byte=st.integers(0, 255))
@examples(300)
def test_garbage_or_a_damaged_head_gives_a_stage_or_none(recording, tail, at, byte):
    """Never an exception: random bytes after the magic, or one byte of a real recording's head changed."""
    for head in (MCAP_MAGIC + tail, recording[:at] + bytes([byte]) + recording[at + 1:800]):
        stage = recording_stage(head)
        assert stage is None or isinstance(stage, str)


def test_the_api_writes_a_bench_report_over_a_recording_only_with_force(recording, tmp_path):
    from uwbcli import api
    from uwbcli.errors import UwbError
    from uwbcli.io.recording_guard import force_setting

    result = api.bench(str(WALK), str(SITE), truth=str(SAMPLES / "sim" / "truth.csv"), methods="ils")
    before = force_setting()  # whatever an earlier test in this process left (a CLI run in-process sets it)
    rec = tmp_path / "rec.mcap"
    rec.write_bytes(recording)
    with pytest.raises(UwbError, match=f"^{rec} is a recording .*use force=True to replace it, or write elsewhere"):
        api.write_bench_report(result, str(rec))
    assert rec.read_bytes() == recording and os.listdir(tmp_path) == ["rec.mcap"]
    api.write_bench_report(result, str(rec), force=True)
    assert api.read_bench_report(str(rec)).index.tolist() == ["ils"] and force_setting() == before  # not left on
    other = tmp_path / "other.json"  # anything else is replaced, force or not
    other.write_text("old")
    api.write_bench_report(result, str(other))
    assert api.read_bench_report(str(other)).index.tolist() == ["ils"]


def test_a_track_is_not_written_over_a_sibling_range_log(tmp_path):
    """hostile-input item 6: `localize log.mcap -o DIR/` beside the original log.csv (the same name) replaced the
    CSV range log with its track; now refused before any work, the log kept; also a converted MCAP log at -o
    FILE; --force replaces it; a track over a track is replaced as before."""
    d = tmp_path / "lias"
    d.mkdir()
    log = d / "walk.csv"
    log.write_bytes(WALK.read_bytes())
    assert run_uwb("convert", log, "-o", d / "walk.mcap").returncode == 0
    before = log.read_bytes()
    r = run_uwb("localize", d / "walk.mcap", "--site", SITE, "--algo", "ils", "-o", f"{d}/")
    assert r.returncode == 1 and r.stderr.decode().splitlines() == [
        f"uwb: error: {log} is a CSV range log; it is not replaced (use --force to replace it, or write elsewhere)"]
    assert log.read_bytes() == before and sorted(os.listdir(d)) == ["walk.csv", "walk.mcap"]
    r = run_uwb("localize", log, "--site", SITE, "--algo", "ils", "-o", d / "walk.mcap")
    assert r.returncode == 1 and "walk.mcap is a range log (uwb convert); it is not replaced" in r.stderr.decode()
    track = d / "track.csv"
    for _ in range(2):  # a track over a track: replaced
        assert run_uwb("localize", log, "--site", SITE, "--algo", "ils", "-o", track).returncode == 0
    r = run_uwb("localize", d / "walk.mcap", "--site", SITE, "--algo", "ils", "-o", f"{d}/", "--force")
    assert r.returncode == 0 and log.read_text().startswith("t,tag,x,y,")


def _range_logs(d: Path) -> tuple[Path, Path]:
    """A CSV range log and a converted MCAP range log in ``d``, neither an input of the commands below."""
    csv_log, mcap_log = d / "other_log.csv", d / "other.mcap"
    csv_log.write_bytes(WALK.read_bytes())
    assert run_uwb("convert", csv_log, "-o", mcap_log).returncode == 0
    return csv_log, mcap_log


_FIX = ["--fix", "A0=0,0", "--fix", "A1=10,0", "--fix", "A2=5,8"]
_BENCH = ["bench", WALK, "--site", SITE, "--truth", SAMPLES / "sim" / "truth.csv", "--algo", "ils", "-q"]
_WRITERS = {  # every command's output onto a range log that is not its input (before: replaced, exit 0)
    "bench --mcap": (_BENCH, "--mcap", "mcap"),
    "bench --json": (_BENCH, "--json", "csv"),
    "bench --markdown": (_BENCH, "--markdown", "csv"),
    "plan --json": (["plan", "--site", SITE], "--json", "csv"),
    "plan -o": (["plan", "--site", SITE], "-o", "mcap"),
    "survey -o": (["survey", SAMPLES / "sim" / "walk.mcap", *_FIX, "-q"], "-o", "csv"),
    "calibrate -o": (["calibrate", "--from-walk", WALK, "--site", SITE, "-q"], "-o", "mcap"),
}


@pytest.mark.parametrize("writer", list(_WRITERS))
def test_no_command_writes_over_a_range_log(tmp_path, writer):
    """Only `localize` refused a range log at its output; the rule now lives where every output passes
    (OutputFile, refuse_input_as_output): each command refuses, one line, exit 1, the log byte for byte kept."""
    args, option, kind = _WRITERS[writer]
    csv_log, mcap_log = _range_logs(tmp_path)
    target = csv_log if kind == "csv" else mcap_log
    before = target.read_bytes()
    r = run_uwb(*args, option, target)
    what = "a CSV range log" if kind == "csv" else "a range log (uwb convert)"
    assert r.returncode == 1 and r.stderr.decode().splitlines()[-1] == (
        f"uwb: error: {target} is {what}; it is not replaced (write elsewhere)"), r.stderr.decode()
    assert target.read_bytes() == before


@pytest.mark.parametrize("log", [SAMPLES / "ros" / "walk_ros2.mcap", SAMPLES / "sim" / "walk.mcap"])
def test_an_mcap_range_log_without_a_uwb_record_is_not_replaced(tmp_path, log):
    """A ROS 2 bag's MCAP of sensor_msgs/Range, or a log uwb 0.1 wrote (no uwb record first): an MCAP that reads
    as a range log, known from its summary's topics and schemas; `bench --mcap` replaced it, exit 0."""
    target = tmp_path / log.name
    target.write_bytes(log.read_bytes())
    assert run_uwb("info", target).returncode == 0  # uwb reads it as a range log
    r = run_uwb(*_BENCH, "--mcap", target)
    assert r.returncode == 1 and r.stderr.decode().splitlines()[-1] == (
        f"uwb: error: {target} is a range log (MCAP); it is not replaced (write elsewhere)"), r.stderr.decode()
    assert target.read_bytes() == log.read_bytes()
    track = tmp_path / "track.mcap"  # a track MCAP is still replaced
    for _ in range(2):
        assert run_uwb("localize", WALK, "--site", SITE, "--algo", "ils", "-o", track).returncode == 0
    assert run_uwb(*_BENCH, "--mcap", track).returncode == 0


def test_convert_and_simulate_replace_only_their_own_mcap(tmp_path):
    """A writer of range logs replaces an MCAP uwb convert or simulate wrote (a re-run); a CSV range log (its
    origin cannot be read: a dataset's original ranges), a ROS bag and a recording need --force (review C:
    `convert -o` replaced a ROS 2 bag and the LIAS ranges.csv, exit 0)."""
    csv_log, mcap_log = _range_logs(tmp_path)
    assert run_uwb("convert", WALK, "-o", mcap_log).returncode == 0  # its own earlier MCAP: a re-run
    bag = tmp_path / "bag.mcap"
    bag.write_bytes((SAMPLES / "ros" / "walk_ros2.mcap").read_bytes())
    for args, target, what in ((("convert", mcap_log, "-o", csv_log), csv_log, "a CSV range log"),
                               (("simulate", "-o", csv_log, "--duration", "5", "--seed", "1"), csv_log,
                                "a CSV range log"),
                               (("convert", WALK, "-o", bag), bag, "a range log (MCAP)")):
        before = target.read_bytes()
        r = run_uwb(*args)
        assert r.returncode == 1 and r.stderr.decode().splitlines()[-1] == (
            f"uwb: error: {target} is {what}; it is not replaced (use --force to replace it, or write elsewhere)"
        ), r.stderr.decode()
        assert target.read_bytes() == before
        assert run_uwb(*args, "--force").returncode == 0
    assert run_uwb("info", bag).returncode == 0


def test_write_bench_report_never_over_a_range_log(tmp_path):
    from uwbcli import api
    from uwbcli.errors import UwbError

    _, mcap_log = _range_logs(tmp_path)
    before = mcap_log.read_bytes()
    result = api.bench(str(WALK), str(SITE), truth=str(SAMPLES / "sim" / "truth.csv"), methods=["ils"])
    with pytest.raises(UwbError, match="other.mcap is a range log .uwb convert.; it is not replaced .use force=True"):
        api.write_bench_report(result, str(mcap_log))
    assert mcap_log.read_bytes() == before
    api.write_bench_report(result, str(mcap_log), force=True)
    assert api.read_bench_report(str(mcap_log)).index.tolist() == ["ils"]


_SITE_WRITERS = {k: v for k, v in _WRITERS.items() if k != "survey -o"} | {
    "doctor --json": (["doctor", WALK, "--site", SITE], "--json"),
    "localize -o": (["localize", WALK, "--site", SITE, "--algo", "ils", "--format", "csv"], "-o"),
}


@pytest.mark.parametrize("writer", list(_SITE_WRITERS))
def test_no_command_but_survey_writes_over_a_site_file(tmp_path, writer):
    """A site file (the anchors as surveyed by tape or total station: what every stage reads) at a report's,
    table's or track's path (`calibrate ... -o site.json`, meant cal.json) was replaced, exit 0; now refused like
    a range log. `uwb survey`, whose output is a site, still replaces one (a re-run)."""
    args = _SITE_WRITERS[writer][:2]
    site = tmp_path / "my-site.json"
    site.write_bytes(SITE.read_bytes())
    r = run_uwb(*args[0], args[1], site)
    assert r.returncode == 1 and r.stderr.decode().splitlines()[-1].startswith(
        f"uwb: error: {site} is a site file; it is not replaced ("), r.stderr.decode()
    assert site.read_bytes() == SITE.read_bytes()
    if writer == "plan --json":
        survey = run_uwb("survey", SAMPLES / "sim" / "walk.mcap", *_FIX, "-q", "-o", site)
        assert survey.returncode == 0, survey.stderr
        assert site.read_bytes() != SITE.read_bytes() and b'"uwb survey"' in site.read_bytes()


def test_a_site_file_is_told_by_its_anchors_not_by_its_first_key(tmp_path):
    """A site file is a JSON object with "anchors" (docs/formats.md): one whose first key is "tag_height" was
    replaced by a track, exit 0; and `uwb plan --json plan.json` run twice refused its own report (it lists the
    anchors first: 'plan.json is a site file'), though a re-run's report is no survey."""
    site = tmp_path / "site.json"
    site.write_text('\ufeff{"tag_height": 0.0,\n "anchors": {"A0": [0, 0], "A1": [10, 0], "A2": [5, 8]}}\n')
    before = site.read_bytes()
    r = run_uwb("localize", WALK, "--site", SITE, "--algo", "ils", "--format", "csv", "-o", site)
    assert r.returncode == 1 and r.stderr.decode().splitlines()[-1].startswith(
        f"uwb: error: {site} is a site file; it is not replaced ("), r.stderr.decode()
    assert site.read_bytes() == before
    report = tmp_path / "plan.json"
    for _ in range(2):
        r = run_uwb("plan", "--site", SITE, "--json", report)
        assert r.returncode == 0, r.stderr.decode()
    assert b'"stage": "plan"' in report.read_bytes()
