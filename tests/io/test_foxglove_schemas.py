"""Every Foxglove message uwb writes validates against the official JSON schemas (vendored from foxglove-sdk in
tests/data/foxglove-schemas, MIT); the scene has a path and an uncertainty ellipse per tag; every MCAP carries
the ``uwb`` metadata record."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from tests.conftest import SAMPLES
from uwbcli.io.mcap_io import McapReadState, iter_mcap_messages

jsonschema = pytest.importorskip("jsonschema")

SCHEMA_DIR = Path(__file__).resolve().parent.parent / "data" / "foxglove-schemas"
SCHEMAS = {f"foxglove.{p.stem}": json.loads(p.read_text()) for p in SCHEMA_DIR.glob("*.json")}
SIM = SAMPLES / "sim"


def validate_foxglove(data: bytes) -> tuple[dict[str, int], McapReadState]:
    """Validate every message whose schema is a Foxglove one; the count per topic and the reader's state."""
    state = McapReadState()
    counts: dict[str, int] = {}
    validators = {name: jsonschema.Draft7Validator(schema) for name, schema in SCHEMAS.items()}
    for m in iter_mcap_messages(io.BytesIO(data), "out", state):
        schema = state.topics[m.topic].schema
        if schema.startswith("foxglove."):
            assert schema in validators, f"{m.topic}: schema {schema} not vendored"
            errors = sorted(validators[schema].iter_errors(m.message), key=str)
            assert not errors, f"{m.topic} message {m.index}: {errors[0].message} at {list(errors[0].path)}"
            counts[m.topic] = counts.get(m.topic, 0) + 1
    return counts, state


def test_the_vendored_schemas_reject_what_the_old_scene_wrote():
    """The test can fail: a SceneEntity without the primitive arrays is invalid, as the issue found."""
    old = {"deletions": [], "entities": [{"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "uwb", "id": "anchors",
                                           "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": True,
                                           "metadata": [], "spheres": [], "texts": []}]}
    assert not jsonschema.Draft7Validator(SCHEMAS["foxglove.SceneUpdate"]).is_valid(old)


@pytest.mark.parametrize("algo", ["ekf-c", "ils"])
def test_track_mcap_scene_is_valid_and_complete(uwb, algo):
    r = uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", algo, "-o", "-",
            "--format", "mcap")
    assert r.returncode == 0, r.stderr
    counts, state = validate_foxglove(r.stdout)
    assert counts["/uwb/anchors"] == 1
    assert counts["/uwb/pose/T0"] > 500
    assert counts["/uwb/path/T0"] >= 50  # a segment a second of the 60 s walk
    rows = [m.message for m in iter_mcap_messages(io.BytesIO(r.stdout), "out") if m.topic == "/uwb/track"]
    fixes = [row for row in rows if row["x"] is not None and row["y"] is not None]
    assert counts["/uwb/pose/T0"] == len(fixes)
    # an ellipse for every fix with a 1-sigma (both methods give sx, sy; a fix whose sigma is not finite has none)
    assert counts["/uwb/uncertainty/T0"] == sum(row["sx"] is not None and row["sy"] is not None for row in fixes)
    assert counts["/uwb/uncertainty/T0"] > 500
    meta = state.metadata["uwb"]
    assert meta["stage"] == "localize" and json.loads(meta["options"])["method"] == algo
    assert json.loads(meta["site"])["sha256"]


def test_path_segments_join_up(uwb):
    """The segments of a tag's path chain: each starts where the previous one ended."""
    r = uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ekf", "-o", "-",
            "--format", "mcap")
    segments = [m.message["entities"][0] for m in iter_mcap_messages(io.BytesIO(r.stdout), "out")
                if m.topic == "/uwb/path/T0"]
    assert len({s["id"] for s in segments}) == len(segments)
    for before, after in zip(segments, segments[1:]):
        assert before["lines"][0]["points"][-1] == after["lines"][0]["points"][0]
    poses = sum(len(s["lines"][0]["points"]) - 1 for s in segments) + 1
    assert poses == sum(1 for m in iter_mcap_messages(io.BytesIO(r.stdout), "out") if m.topic == "/uwb/pose/T0")


def test_range_log_mcap_from_a_capture_carries_the_anchors_and_is_valid(uwb, tmp_path):
    out = tmp_path / "rec.mcap"
    site = SAMPLES / "captures" / "site.json"
    r = uwb("record", "--input", SAMPLES / "captures" / "trek1000_tag_t0.txt", "--site", site, "-o", out, "-q")
    assert r.returncode == 0, r.stderr
    assert b"start at 1970-01-01" in r.stderr  # TREK1000 ticks have no date: the user is told to pass --start
    counts, state = validate_foxglove(out.read_bytes())
    assert counts["/uwb/anchors"] == 1 and state.metadata["uwb"]["stage"] == "record"
    scene = next(m.message for m in iter_mcap_messages(io.BytesIO(out.read_bytes()), "out")
                 if m.topic == "/uwb/anchors")
    assert [t["text"] for t in scene["entities"][0]["texts"]] == list(json.loads(site.read_text())["anchors"])
    dated = tmp_path / "dated.mcap"
    r = uwb("record", "--input", SAMPLES / "captures" / "trek1000_tag_t0.txt", "--start", "2026-12-20T10:00:00Z",
            "-o", dated, "-q")
    assert r.returncode == 0 and b"1970" not in r.stderr


def test_convert_with_a_site_writes_the_anchors(uwb, tmp_path):
    out = tmp_path / "walk.mcap"
    r = uwb("convert", SIM / "walk.csv", "--site", SIM / "site.json", "-o", out)
    assert r.returncode == 0, r.stderr
    counts, _ = validate_foxglove(out.read_bytes())
    assert counts == {"/uwb/anchors": 1}
    r = uwb("localize", out, "--site", SIM / "site.json", "--algo", "ils", "-o", tmp_path / "t.csv")
    assert r.returncode == 0, r.stderr  # the anchors topic is uwb's own: read past, not warned about
    assert b"warning" not in r.stderr


def test_bench_mcap_has_every_method_and_the_truth(uwb, tmp_path):
    out = tmp_path / "bench.mcap"
    r = uwb("bench", SIM / "walk.mcap", "--site", SIM / "site.json", "--truth", SIM / "truth.csv", "--algo",
            "ils,ekf-c", "--repeat", "1", "--mcap", out)
    assert r.returncode == 0, r.stderr
    counts, state = validate_foxglove(out.read_bytes())
    truth_rows = len((SIM / "truth.csv").read_text().splitlines()) - 1
    assert counts["/uwb/truth/all"] == truth_rows and counts["/uwb/path/all/truth"] >= 50
    for method in ("ils", "ekf-c"):
        assert counts[f"/uwb/pose/T0/{method}"] > 500 and counts[f"/uwb/path/T0/{method}"] >= 50
    assert state.metadata["uwb"]["stage"] == "bench"
    times = [m.log_time_ns for m in iter_mcap_messages(io.BytesIO(out.read_bytes()), "out")]
    assert times == sorted(times)


def test_bench_with_a_reference_path_draws_it(uwb, tmp_path):
    r = uwb("bench", SIM / "walk.mcap", "--site", SIM / "site.json", "--path", SIM / "path.csv", "--algo", "ils",
            "--repeat", "1", "--mcap", "-")
    assert r.returncode == 0, r.stderr
    counts, _ = validate_foxglove(r.stdout)
    assert counts["/uwb/truth/reference"] == 1 and "/uwb/truth/all" not in counts
