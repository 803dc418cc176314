"""A JSON input saved with a UTF-8 BOM (Windows Notepad does) is read as without it, as CSV inputs are (before:
`not valid JSON: Unexpected UTF-8 BOM (decode using utf-8-sig)`)."""

from __future__ import annotations

from tests.conftest import SAMPLES, run_uwb

SIM = SAMPLES / "sim"


def test_a_site_and_a_calibration_with_a_bom_are_read(tmp_path):
    site, cal = tmp_path / "site.json", tmp_path / "cal.json"
    site.write_bytes(b"\xef\xbb\xbf" + (SIM / "site.json").read_bytes())
    cal.write_bytes(b"\xef\xbb\xbf" + (SIM / "errors.json").read_bytes())
    with_bom = run_uwb("localize", SIM / "walk.csv", "--site", site, "--algo", "ils", "--calibration", cal)
    plain = run_uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ils", "--calibration",
                    SIM / "errors.json")
    assert with_bom.returncode == 0, with_bom.stderr
    assert with_bom.stdout == plain.stdout and with_bom.stdout.count(b"\n") == 601
    twice = tmp_path / "twice.json"  # one BOM is an encoding mark; a second one is text, and not JSON
    twice.write_bytes(b"\xef\xbb\xbf" * 2 + (SIM / "site.json").read_bytes())
    proc = run_uwb("localize", SIM / "walk.csv", "--site", twice, "--algo", "ils")
    assert proc.returncode == 1 and proc.stderr.startswith(f"uwb: error: {twice}:1: not valid JSON".encode())


def test_a_json_input_that_is_not_utf8_is_refused_naming_its_line(tmp_path):
    """A site saved as Latin-1 (a name "Küche") was decoded with U+FFFD for the byte, without a word, and a
    calibration's or site's text changed under the user; JSON is UTF-8 (RFC 8259): one line, file and line."""
    text = (SIM / "site.json").read_text().replace('"anchors"', '"name": "K\u00fcche", "anchors"', 1)
    latin, utf8 = tmp_path / "latin.json", tmp_path / "utf8.json"
    latin.write_bytes(text.encode("latin-1"))
    utf8.write_bytes(text.encode("utf-8"))
    proc = run_uwb("localize", SIM / "walk.csv", "--site", latin, "--algo", "ils")
    assert proc.returncode == 1 and proc.stdout == b""
    assert proc.stderr.decode() == f"uwb: error: {latin}:2: not UTF-8 text (byte 0xfc): save the file as UTF-8\n"
    assert run_uwb("localize", SIM / "walk.csv", "--site", utf8, "--algo", "ils").returncode == 0


def test_a_json_input_with_a_bom_that_is_not_utf8_names_the_byte_and_line_it_has(tmp_path):
    """With a BOM, the offset of the bad byte was the decoder's (after the BOM's 3 bytes) but read in the whole
    file: `byte 0x20` (a space 3 bytes before the 0xfc of "Küche"), and the line of that earlier byte."""
    text = (SIM / "site.json").read_text().replace('"anchors"', '"name":\n"K\u00fcche", "anchors"', 1)
    latin = tmp_path / "latin.json"
    latin.write_bytes(b"\xef\xbb\xbf" + text.encode("latin-1"))
    proc = run_uwb("localize", SIM / "walk.csv", "--site", latin, "--algo", "ils")
    assert proc.returncode == 1 and proc.stdout == b""
    assert proc.stderr.decode() == f"uwb: error: {latin}:3: not UTF-8 text (byte 0xfc): save the file as UTF-8\n"
