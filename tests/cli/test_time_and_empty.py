"""Issue 13 items 7 and 8 through the real `uwb`: time anomalies reported by record, info and localize; a run
that writes no epoch exits 1 with the reason and leaves an existing output alone."""

from __future__ import annotations

import json

from tests.conftest import SAMPLES, run_uwb
from uwbcli.io.devices import format_report

CAPTURES = SAMPLES / "captures"
SIM = SAMPLES / "sim"
RTLS = CAPTURES / "20170412_101500RTLS_log.txt"


def spliced_csv(tmp_path, back_s: float = 109.1):
    """The simulated walk (10 Hz) with its second half shifted back by ``back_s``: mid-log, t jumps back by
    ``back_s`` minus one step (109.0 s), as in a spliced log."""
    lines = (SIM / "walk.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    out = [header]
    for k, row in enumerate(rows):
        t, rest = row.split(",", 1)
        value = float(t) - (back_s if k >= len(rows) // 2 else 0.0)
        out.append(f"{value!r},{rest}")
    path = tmp_path / "walk.csv"
    path.write_text("\n".join(out) + "\n")
    return path


def test_localize_warns_of_a_backward_jump_once(tmp_path):
    log = spliced_csv(tmp_path)
    r = run_uwb("localize", log, "--site", SIM / "site.json", "--algo", "ekf-c", "-o", tmp_path / "t.csv")
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.decode().splitlines() if "backward time jump" in ln]
    assert len(lines) == 1
    assert lines[0].startswith(f"uwb: warning: {log}: 1 backward time jump(s) (largest 109.0 s, first at t=")


def test_info_says_a_spliced_log_is_not_in_time_order(tmp_path):
    log = spliced_csv(tmp_path)
    r = run_uwb("info", log, "--json")
    summary = json.loads(r.stdout)
    assert summary["first_t"] > summary["last_t"] and not summary["in_time_order"]
    assert summary["duration_s"] > 0  # the span, max - min
    assert summary["time"]["backward_jumps"]["count"] == 1
    assert abs(summary["time"]["backward_jumps"]["largest_s"] - 109.0) < 0.05
    text = run_uwb("info", log).stdout.decode()
    assert "not in time order" in text and "1 backward time jump(s)" in text


def test_record_reports_a_spliced_rtls_log(tmp_path):
    spliced = tmp_path / "20170412_101500RTLS_log.txt"
    spliced.write_bytes(RTLS.read_bytes() * 2)  # the same session twice: t jumps back at the join
    r = run_uwb("record", "--input", spliced, "-o", tmp_path / "w.mcap")
    assert r.returncode == 0, r.stderr
    assert "1 backward time jump(s) (largest 19.9 s" in r.stderr.decode()
    info = json.loads(run_uwb("info", tmp_path / "w.mcap", "--json").stdout)
    assert str(info["metadata"]["uwb.record"]["time_backward_jumps"]) == "1"


def trek_with_gap(gap_s: float) -> bytes:
    """A TREK1000 tag at 10 Hz, then silence for ``gap_s`` while its 8-bit RSEQ keeps counting."""
    out, seq, tick = [], 0x10, 0x00100000
    for k in range(60):
        if k == 30:
            missed = int(round(gap_s * 10)) - 1
            seq += missed
            tick += 100 * missed
        out.append(format_report("mc", [1000 + k, 2000, 3000, 4000], nranges=0x100 + k, seq=seq & 0xFF, tick=tick))
        seq += 1
        tick += 100
    return b"".join(out)


def test_record_and_info_count_a_72_s_gap_with_a_sequence_wrap(tmp_path):
    capture = tmp_path / "gap.txt"
    capture.write_bytes(trek_with_gap(72.0))
    r = run_uwb("record", "--input", capture, "-o", tmp_path / "g.mcap")
    assert r.returncode == 0, r.stderr
    err = r.stderr.decode()
    assert "1 gap(s) longer than 5 s (largest 72.0 s" in err
    assert "1 sequence-number wrap(s)" in err and "512 more reports missed" in err
    info = run_uwb("info", tmp_path / "g.mcap").stdout.decode()
    assert "1 sequence-number wrap(s)" in info
    loc = run_uwb("localize", tmp_path / "g.mcap", "--site", CAPTURES / "site.json", "--algo", "ils",
                  "-o", tmp_path / "t.csv")
    assert "1 sequence-number wrap(s)" in loc.stderr.decode() and "1 gap(s) longer than 5 s" in loc.stderr.decode()


# -- item 8: zero output ---------------------------------------------------------------------------------


def test_record_rtls_log_read_as_trek1000_exits_1_and_names_the_format(tmp_path):
    out = tmp_path / "walk.mcap"
    out.write_bytes(b"an earlier recording")
    # --force (issue 14: an existing recording is replaced only when asked): even so, no epoch leaves it alone
    r = run_uwb("record", "--input", RTLS, "--format", "trek1000", "-o", out, "--force")
    assert r.returncode == 1
    last = r.stderr.decode().strip().splitlines()[-1]
    assert last.startswith(f"uwb: error: {RTLS}: no epochs") and "DecaRangeRTLS" in last and "--format rtls" in last
    assert out.read_bytes() == b"an earlier recording"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".uwb")]


def test_record_dwm1001_lep_log_says_the_tag_must_print_lec(tmp_path):
    capture = tmp_path / "lep.txt"
    capture.write_bytes(b"dwm> lep\r\n" + b"".join(b"POS,1.%02d,2.31,0.91,63\r\n" % k for k in range(20)))
    r = run_uwb("record", "--input", capture, "-o", tmp_path / "x.mcap")
    assert r.returncode == 1
    last = r.stderr.decode().strip().splitlines()[-1]
    assert last.startswith("uwb: error:") and "`lec`" in last and "lep" in last
    assert not (tmp_path / "x.mcap").exists()
    # a listener's lep lines (POS,<idx>,<tagid>,x,y,z,qf,x<hh>) are not even positions to the parser
    capture.write_bytes(b"dwm> lep\r\n" + b"".join(b"POS,%d,0C2B,1.52,2.31,0.91,63,x0A\r\n" % k for k in range(3)))
    r = run_uwb("record", "--input", capture, "--format", "dwm1001", "-o", tmp_path / "x.mcap")
    assert r.returncode == 1 and b"`lec`" in r.stderr.strip().splitlines()[-1]


def test_localize_and_convert_of_a_log_without_epochs_exit_1(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("t,tag,A0,A1,A2\n")
    for algo in ("ekf-c", "selfcal"):
        track = tmp_path / "track.csv"
        track.write_text("keep me\n")
        r = run_uwb("localize", empty, "--site", SIM / "site.json", "--algo", algo, "-o", track)
        assert r.returncode == 1
        last = r.stderr.decode().strip().splitlines()[-1]
        assert last == f"uwb: error: {empty}: no epochs: the CSV has a header but no rows"
        assert track.read_text() == "keep me\n"
    for name in ("out.mcap", "out.csv"):
        r = run_uwb("convert", empty, "-o", tmp_path / name)
        assert r.returncode == 1 and b"no epochs" in r.stderr and not (tmp_path / name).exists()
    # a recording that kept only device lines (the old zero-epoch record output) is named as such
    r = run_uwb("record", "--input", RTLS, "--format", "trek1000", "-o", "-")
    assert r.returncode == 1
    mcap = tmp_path / "device-only.mcap"
    mcap.write_bytes(r.stdout)
    r = run_uwb("localize", mcap, "--site", SIM / "site.json", "--algo", "ils", "-o", tmp_path / "t.csv")
    assert r.returncode == 1 and b"no /uwb/ranges message, only" in r.stderr
