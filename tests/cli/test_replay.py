"""A block of ranges re-sent with fresh timestamps (a logger re-sending its buffer): before, every method gave the
replayed rows `ok` fixes metres off and `uwb doctor` found nothing. Range preparation's replay screen
(model/replay.py) makes those fixes `suspect` with one warning naming the spans; doctor names them too."""

from __future__ import annotations

import csv
import json

import numpy as np

from tests.conftest import SAMPLES, run_uwb
from uwbcli.model.replay import RUN


def _replay(src, dst, start_s: float, end_s: float, back_s: float) -> tuple[float, float, int]:
    """``src`` with each tag's rows of [start, end) s (from its first row) carrying the ranges of its rows
    ``back_s`` earlier: the first replayed time, the first repeated row's, and the rows replayed."""
    rows = list(csv.reader(src.read_text().splitlines()))
    header, body = rows[0], rows[1:]
    t0 = float(body[0][0])
    by_tag: dict[str, list[int]] = {}
    for i, row in enumerate(body):
        by_tag.setdefault(row[1], []).append(i)
    out = [list(r) for r in body]
    replayed, source = 0, []
    for idx in by_tag.values():
        t = np.array([float(body[i][0]) - t0 for i in idx])
        period = float(np.median(np.diff(t)))
        back = int(round(back_s / period))
        for k, i in enumerate(idx):
            if start_s <= t[k] < end_s:
                out[i][2:] = body[idx[k - back]][2:]
                source.append(float(body[idx[k - back]][0]))
                replayed += 1
    first = min(float(body[i][0]) for idx in by_tag.values() for i in idx if start_s <= float(body[i][0]) - t0)
    dst.write_text("\n".join(",".join(r) for r in [header] + out) + "\n")
    return first, min(source), replayed


def _track(path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text().splitlines()))


def _localize(log, site, out, *extra) -> str:
    proc = run_uwb("localize", log, "--site", site, "-o", out, *extra)
    assert proc.returncode == 0, proc.stderr
    return proc.stderr.decode()


def test_a_replayed_block_of_a_simulated_walk_is_suspect_and_named(tmp_path):
    sim = tmp_path / "sim"
    assert run_uwb("simulate", "-d", sim, "--anchors", "4", "--layout", "corners", "--seed", "1",
                   "--log-format", "csv").returncode == 0
    log, site = tmp_path / "replay.csv", sim / "site.json"
    first, source, n = _replay(sim / "walk.csv", log, 30.0, 40.0, 10.0)
    for algo in ("ils", "ekf-c"):
        err = _localize(log, site, tmp_path / f"{algo}.csv", "--algo", algo)
        assert f"replayed ranges: rows whose whole range vector repeats earlier rows' in a run (t {first:.3f}-" in err
        assert f"({n} rows) repeat t {source:.3f}-" in err
        track = _track(tmp_path / f"{algo}.csv")
        replayed = [r for r in track if first <= float(r["t"]) < first + 10.0]
        repeated = [r for r in track if source <= float(r["t"]) < source + 10.0]
        assert sum(r["status"] == "ok" for r in repeated) >= 15  # ils: the statuses the old code gave the replay
        assert [r["status"] for r in replayed[RUN - 1:] if r["status"] == "ok"] == []
    proc = run_uwb("doctor", log, "--site", site, "--json", tmp_path / "d.json")
    assert proc.returncode == 0 and b"replay " in proc.stdout
    [finding] = [f for f in json.loads((tmp_path / "d.json").read_text())["findings"] if f["check"] == "replay"]
    assert finding["tag"] == "T0" and f"t {first:.3f}-" in finding["message"]
    clean = run_uwb("doctor", sim / "walk.csv", "--site", site)
    assert clean.returncode == 0 and b"nothing found" in clean.stdout


def test_a_replayed_block_of_the_lias_sample_is_suspect_for_every_tag(tmp_path):
    log, site = tmp_path / "lias_replay.csv", SAMPLES / "lias" / "site.json"
    first, _, n = _replay(SAMPLES / "lias" / "dynamic-ranges.csv", log, 10.0, 15.0, 5.0)
    err = _localize(log, site, tmp_path / "t.csv", "--algo", "ils", "--tag-height", "0.97")
    assert err.count("replayed ranges") == 1 and err.count(" repeat t ") == 3  # one span a tag, one warning
    rows = _track(tmp_path / "t.csv")
    replayed = [r for r in rows if first + 0.1 <= float(r["t"]) < first + 4.95]
    assert len(replayed) > 1000 and not any(r["status"] == "ok" for r in replayed)
    assert sum(r["status"] == "ok" for r in rows) > 0.5 * (len(rows) - n)  # the rest keep their ok share


def test_static_logs_raise_no_replay_alarm(tmp_path):
    """A static tag repeats a whole vector by chance now and then (the LIAS static sessions: 3 lone equal vectors
    in 37,104 rows), never a run: no alarm."""
    sim = tmp_path / "static"
    assert run_uwb("simulate", "-d", sim, "--static", "3", "2", "--seed", "2", "--log-format", "csv").returncode == 0
    err = _localize(sim / "walk.csv", sim / "site.json", tmp_path / "s.csv", "--algo", "ils")
    err += _localize(SAMPLES / "lias" / "static-ranges.csv", SAMPLES / "lias" / "static-site.json",
                     tmp_path / "l.csv", "--algo", "ils", "--tag-height", "0.97")
    assert "replayed" not in err
