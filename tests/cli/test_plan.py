"""`uwb plan` through the installed entry point: the bound is bench's, what-if, suggestions, the map."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from tests.conftest import SAMPLES


@pytest.fixture(scope="module", params=["2d", "3d"])
def sim(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tests.conftest import run_uwb

    d = tmp_path_factory.mktemp(f"plan{request.param}")
    extra = ["--anchor-height", "2.4"] if request.param == "3d" else []
    p = run_uwb("simulate", "-d", d, "--anchors", "5", "--layout", "corners", "--duration", "20",
                "--log-format", "mcap", *extra)
    assert p.returncode == 0, p.stderr.decode()
    return d


def plan_json(uwb, *args: object) -> dict:
    p = uwb("plan", *args, "--json", "-")
    assert p.returncode == 0, p.stderr.decode()
    text = p.stdout.decode()
    return json.loads(text[text.index("{"):])


def test_plan_agrees_with_bench_crlb_column(uwb, sim: Path, tmp_path: Path) -> None:
    bench_json = tmp_path / "bench.json"
    p = uwb("bench", sim / "walk.mcap", "--site", sim / "site.json", "--truth", sim / "truth.csv",
            "--algo", "ils,ils-c", "--score", "all", "--json", bench_json)  # the bound over every epoch, as plan
    assert p.returncode == 0, p.stderr.decode()
    crlb = {m["name"]: m["crlb_rmse_m"] for m in json.loads(bench_json.read_text())["methods"]}
    for method, bias in (("ils", "none"), ("ils-c", "common")):
        doc = plan_json(uwb, "--site", sim / "site.json", "--at", sim / "truth.csv", "--bias", bias)
        assert abs(doc["rms_m"] - crlb[method]) < 1e-9


def test_what_if_remove_and_add(uwb, sim: Path) -> None:
    site = sim / "site.json"
    base = plan_json(uwb, "--site", site, "--room", "10", "8")["summary"]
    removed = plan_json(uwb, "--site", site, "--room", "10", "8", "--remove", "A4")["summary"]
    assert removed["mean_m"] > base["mean_m"]
    z = ",2.4" if json.loads(site.read_text())["anchors"]["A0"].__len__() == 3 else ""
    added = plan_json(uwb, "--site", site, "--room", "10", "8", "--add", f"5,8{z}")
    assert added["summary"]["mean_m"] < base["mean_m"] and "+1" in added["anchors"]
    for key in ("mean_m", "p95_m", "worst_m", "worst_xy", "no_fix_share", "mean_gdop"):
        assert key in base


def test_greedy_suggestion_lowers_the_mean(uwb, sim: Path, tmp_path: Path) -> None:
    doc = plan_json(uwb, "--site", sim / "site.json", "--room", "10", "8", "--suggest", "2", "--cell", "0.5")
    picks = doc["suggestions"]
    assert len(picks) == 2 and picks[1]["mean_m"] <= picks[0]["mean_m"] < doc["summary"]["mean_m"]
    cand = tmp_path / "cand.csv"
    cand.write_text("x,y\n5,8\n0,4\n5,4\n")
    if len(json.loads((sim / "site.json").read_text())["anchors"]["A0"]) == 2:
        doc = plan_json(uwb, "--site", sim / "site.json", "--room", "10", "8", "--candidates", cand, "--suggest", "1")
        assert len(doc["suggestions"]) == 1 and doc["suggestions"][0]["position"] in ([5.0, 8.0], [0.0, 4.0],
                                                                                        [5.0, 4.0])


def test_png_map(uwb, sim: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "map.png"
    p = uwb("plan", "--site", sim / "site.json", "--room", "10", "8", "-o", out, "--suggest", "1", "--cell", "0.5")
    assert p.returncode == 0, p.stderr.decode()
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_without_matplotlib_the_numbers_only(uwb, sim: Path, tmp_path: Path) -> None:
    shim = tmp_path / "shim" / "matplotlib"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text("raise ImportError('no matplotlib here')\n")
    env = {"PYTHONPATH": str(shim.parent) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = tmp_path / "map.png"
    p = uwb("plan", "--site", sim / "site.json", "-o", out, env=env)
    assert p.returncode == 0, p.stderr.decode()
    assert "position CRLB: mean" in p.stdout.decode()
    assert "matplotlib is not installed" in p.stderr.decode() and not out.exists()


def test_bad_input(uwb, sim: Path) -> None:
    p = uwb("plan", "--site", sim / "site.json", "--remove", "A9")
    assert p.returncode == 1 and "--remove names anchor(s) A9" in p.stderr.decode()
    assert uwb("plan", "--site", sim / "site.json", "--add", "1,x").returncode == 2
    assert uwb("plan").returncode == 2


def test_a_tag_height_on_a_2d_site_is_an_error_as_in_localize(uwb, tmp_path):
    """`uwb plan --site 2D.json --tag-height 1` drew the 2D bound and ignored the height without a word; localize
    refuses it (Site.resolve_tag_height, the one check): so does plan now, before any output."""
    site = SAMPLES / "sim" / "site.json"
    walk = SAMPLES / "sim" / "walk.csv"
    for command in (("plan", "--site", site, "-o", tmp_path / "map.png"),
                    ("localize", walk, "--site", site, "--algo", "ils", "-o", tmp_path / "t.csv")):
        done = uwb(*command, "--tag-height", "1.0")
        assert done.returncode == 1 and done.stdout == b"", command
        assert done.stderr.decode() == ("uwb: error: --tag-height: a tag height needs anchors with z (the site's "
                                        "anchors are 2D)\n"), command
    assert not (tmp_path / "map.png").exists()
