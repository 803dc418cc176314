"""MCAP output options through the installed `uwb`: ``--mcap-compression zstd|lz4|none`` (record, localize,
convert, simulate, bench) and ``uwb localize --no-foxglove`` (the track alone), on the shipped sample walk and
capture. Each lz4 / none file validates with mcap's own reader (CRCs checked, every message read), holds the
messages of the zstd file, and every uwb reader reads it (localize, convert, bench give the zstd file's
results); an MCAP-only option with a CSV output is a usage error."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.conftest import SAMPLES, run_uwb

SITE = SAMPLES / "sim" / "site.json"
CAPTURE = SAMPLES / "captures" / "trek1000_tag_t0.txt"
CHUNK_FIELD = {"zstd": "zstd", "lz4": "lz4", "none": ""}  # a chunk record's compression field


def _ok(*args: object, input: bytes | None = None) -> bytes:
    r = run_uwb(*map(str, args), input=input)
    assert r.returncode == 0, r.stderr.decode()
    return r.stdout


def _read(data: bytes) -> tuple[set[str], list[tuple]]:
    """mcap's reader with CRC validation: the chunks' compression fields and every message (topic, data, log
    time, sequence) in file order."""
    import io

    from mcap.reader import make_reader
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    fields = {r.compression for r in StreamReader(io.BytesIO(data), emit_chunks=True).records if isinstance(r, Chunk)}
    read = make_reader(io.BytesIO(data), validate_crcs=True).iter_messages(log_time_order=False)
    return fields, [(c.topic, m.data, m.log_time, m.sequence) for _, c, m in read]


@pytest.fixture(scope="module")
def tracks(tmp_path_factory) -> dict[str, bytes]:
    """The sample walk's ekf-c track as MCAP: zstd (the default), lz4, none, and --no-foxglove
    --mcap-compression lz4 live to a pipe (-o - --format mcap)."""
    d = tmp_path_factory.mktemp("tracks")
    log = d / "walk.mcap"
    shutil.copy(SAMPLES / "sim" / "walk.mcap", log)
    out = {}
    for name, extra in (("zstd", []), ("lz4", ["--mcap-compression", "lz4"]), ("none", ["--mcap-compression", "none"])):
        _ok("localize", log, "--site", SITE, "--algo", "ekf-c", "-o", d / f"{name}.mcap", *extra)
        out[name] = (d / f"{name}.mcap").read_bytes()
    out["piped"] = _ok("localize", "-", "--site", SITE, "--algo", "ekf-c", "-o", "-", "--format", "mcap",
                       "--no-foxglove", "--mcap-compression", "lz4", input=log.read_bytes())
    return out


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_a_compression_holds_the_zstd_files_messages(tracks, compression):
    fields, messages = _read(tracks[compression])
    zstd_fields, zstd_messages = _read(tracks["zstd"])
    assert fields == {CHUNK_FIELD[compression]} and zstd_fields == {"zstd"}
    assert messages == zstd_messages and len(messages) > 1200
    assert len(tracks["none"]) > len(tracks["lz4"]) > len(tracks["zstd"])


def test_no_foxglove_is_the_full_files_track_alone(tracks):
    """One channel, /uwb/track, with exactly the full file's /uwb/track messages (times and sequence numbers
    too), written live to a pipe with lz4 chunks."""
    fields, messages = _read(tracks["piped"])
    full = [m for m in _read(tracks["zstd"])[1] if m[0] == "/uwb/track"]
    assert {m[0] for m in messages} == {"/uwb/track"} and len(full) == 600
    assert messages == full and fields == {"lz4"}


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """Range logs written with each compression: `uwb record` of the sample capture (zstd, lz4) and `uwb
    simulate` (zstd, none, the same seed)."""
    d = tmp_path_factory.mktemp("logs")
    out = {}
    for compression in ("zstd", "lz4"):
        out[f"record {compression}"] = d / f"rec-{compression}.mcap"
        _ok("record", "--input", CAPTURE, "-q", "-o", out[f"record {compression}"], "--mcap-compression", compression)
    for compression in ("zstd", "none"):
        _ok("simulate", "-d", d / compression, "--duration", "20", "--log-format", "mcap", "--mcap-compression",
            compression)
        out[f"simulate {compression}"] = d / compression / f"sim-{compression}.mcap"  # a name of its own
        (d / compression / "walk.mcap").rename(out[f"simulate {compression}"])
    return out


@pytest.mark.parametrize("source,compression", [("record", "lz4"), ("simulate", "none")])
def test_every_reader_reads_every_compression(logs, source, compression, tmp_path):
    """mcap's reader (CRCs) and uwb's: convert, localize and bench (each given both logs) give on the lz4 /
    none log what they give on the zstd one."""
    import json

    log, same = logs[f"{source} {compression}"], logs[f"{source} zstd"]
    fields, messages = _read(log.read_bytes())
    assert fields == {CHUNK_FIELD[compression]} and messages == _read(same.read_bytes())[1] and len(messages) >= 200
    site = SAMPLES / "captures" / "site.json" if source == "record" else same.parent / "site.json"
    _ok("convert", log, same, "-o", f"{tmp_path}/logs/")
    _ok("localize", log, same, "--site", site, "--algo", "ckf-c", "-o", f"{tmp_path}/tracks/")
    for folder in ("logs", "tracks"):
        a, b = (tmp_path / folder / f"{p.stem}.csv" for p in (log, same))
        assert a.read_bytes() == b.read_bytes() and len(a.read_bytes().splitlines()) >= 200
    if source == "simulate":  # a truth to bench against
        report = json.loads(_ok("bench", log, same, "--site", site, "--truth", same.parent / "truth.csv", "--algo",
                                "ekf-c", "--repeat", "1", "--json", "-"))
        rmse = [f["methods"][0]["rmse_m"] for f in report["files"]]
        assert len(rmse) == 2 and rmse[0] == rmse[1] > 0
        _ok("bench", log, "--site", site, "--truth", same.parent / "truth.csv", "--algo", "ekf-c", "--repeat", "1",
            "--mcap", tmp_path / "bench.mcap", "--mcap-compression", compression)
        fields, messages = _read((tmp_path / "bench.mcap").read_bytes())
        assert fields == {CHUNK_FIELD[compression]} and {m[0] for m in messages} >= {"/uwb/anchors"}


def test_convert_writes_the_compression_asked(logs, tmp_path):
    _ok("convert", logs["simulate zstd"], "-o", tmp_path / "lz4.mcap", "--mcap-compression", "lz4")
    fields, messages = _read((tmp_path / "lz4.mcap").read_bytes())
    source = _read(logs["simulate zstd"].read_bytes())[1]
    assert fields == {"lz4"} and [m[1] for m in messages] == [m[1] for m in source] and len(source) == 200


@pytest.mark.parametrize("args,flag", [
    (["localize", "{log}", "--site", str(SITE), "--algo", "ekf-c", "-o", "{tmp}/t.csv", "--no-foxglove"],
     "--no-foxglove"),
    (["localize", "{log}", "--site", str(SITE), "--algo", "ekf-c", "-o", "-", "--mcap-compression", "lz4"],
     "--mcap-compression"),
    (["convert", "{log}", "-o", "{tmp}/w.csv", "--mcap-compression", "none"], "--mcap-compression"),
    (["convert", "{log}", str(SAMPLES / "lias" / "dynamic-ranges.csv"), "-o", "{tmp}/d/", "--mcap-compression",
      "none"], "--mcap-compression"),  # refused before the folder is made
    (["simulate", "-d", "{tmp}/s", "--log-format", "csv", "--mcap-compression", "lz4"], "--mcap-compression"),
    (["bench", "{log}", "--site", str(SITE), "--mcap-compression", "lz4"], "--mcap-compression"),
])
def test_an_mcap_option_without_mcap_output_is_a_usage_error(args, flag, tmp_path):
    log = SAMPLES / "sim" / "walk.mcap"
    r = run_uwb(*[a.format(log=log, tmp=tmp_path) for a in args])
    assert r.returncode == 2
    assert f"Error: {flag} applies to MCAP output (" in r.stderr.decode()
    assert not list(tmp_path.iterdir()) and r.stdout == b""
