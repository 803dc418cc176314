"""`uwb plan` on maps too large to compute: one line, exit 1 (before, numpy's MemoryError traceback: a 1e6 m site
at the default cell asked for 116 TiB, --room 1000 1000 --cell 0.1 for 4.5 GiB, a 20,000-anchor site for 94 GiB)."""

from __future__ import annotations

import json
import resource
import subprocess

from tests.conftest import SAMPLES, run_uwb, uwb_executable

SITE = SAMPLES / "sim" / "site.json"


def one_error(proc) -> str:
    err = proc.stderr.decode()
    assert proc.returncode == 1 and "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uwb: error: "), err
    return lines[0]


def test_a_grid_of_too_many_cells_is_refused(tmp_path):
    line = one_error(run_uwb("plan", "--site", SITE, "--room", "1000", "1000", "--cell", "0.1"))
    assert "--cell: the map would have 100,000,000 cells (10,000 x 10,000 of 0.1 m" in line
    huge = tmp_path / "huge.json"
    huge.write_text(json.dumps({"anchors": {"A0": [0, 0], "A1": [1e6, 0], "A2": [5, 1e6]}}))
    assert "16,000,000,000,000 cells" in one_error(run_uwb("plan", "--site", huge))


def test_too_many_anchors_for_the_map_is_refused(tmp_path):
    many = tmp_path / "many.json"
    many.write_text(json.dumps({"anchors": {f"A{i}": [i % 100, i // 100] for i in range(20000)}}))
    line = one_error(run_uwb("plan", "--site", many))
    assert "the bound over 315,216 points with 20,000 anchors (bias none) is too much to compute" in line
    line = one_error(run_uwb("plan", "--site", SITE, "--room", "10000", "10000", "--cell", "10", "--suggest", "16"))
    assert "maps of 1,000,000 points" in line


def test_the_bound_in_blocks_is_the_bound_in_one_piece(monkeypatch):
    """bound_at computes over blocks of points (bounded memory): each point's bound is its own, so blocks of 100
    floats (a few points each) give bench's bound of the whole grid bit for bit, for every bias model."""
    import numpy as np

    from uwbcli.bench.crlb import crlb_epochs
    from uwbcli.plan import maps

    points = maps.room_grid(-2.0, -2.0, 12.0, 10.0, 0.5).points  # 672 cells, some outside the anchors
    anchors = np.array(list(json.loads(SITE.read_text())["anchors"].values()), dtype=float)
    monkeypatch.setattr(maps, "BLOCK_ELEMENTS", 100)
    for bias in ("none", "common", "per_channel"):
        whole = crlb_epochs(points, anchors, 0.1, bias, bias_sigma_m=0.5)  # type: ignore[arg-type]
        blocks = maps.bound_at(points, anchors, maps.BoundModel(0.1, bias))  # type: ignore[arg-type]
        assert np.array_equal(whole, blocks, equal_nan=True)


def _at_most_3_gb() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))


def test_bench_bounds_on_a_large_site_are_over_the_anchors_that_ranged(tmp_path):
    """bench's per-channel bounds on a 2,000-anchor site of which 3 range: before, numpy asked for 18 GiB (an
    n x m x (m + 2) array) and the run was a MemoryError traceback; an anchor without a range adds nothing to a
    bound, so the bounds are the 3-anchor site's."""
    site = json.loads(SITE.read_text())
    site["anchors"].update({f"X{i}": [(i % 50) * 0.2, 8 + (i // 50) * 0.2] for i in range(1997)})
    big = tmp_path / "big.json"
    big.write_text(json.dumps(site))
    reports = []
    for s in (SITE, big):
        out = tmp_path / f"{s.stem}-report.json"
        args = ["bench", SAMPLES / "sim" / "walk.csv", "--site", s, "--truth", SAMPLES / "sim" / "truth.csv",
                "--algo", "ekf-ec", "--score", "all", "--repeat", "1", "--json", out, "-q"]
        proc = subprocess.run([uwb_executable(), *map(str, args)], capture_output=True, timeout=120,
                              preexec_fn=_at_most_3_gb)  # a regression is a MemoryError, not the machine's OOM
        assert proc.returncode == 0, proc.stderr
        reports.append(json.loads(out.read_text())["methods"][0])
    small, large = reports
    assert abs(small["crlb_rmse_m"] - large["crlb_rmse_m"]) < 1e-9
    assert abs(small["pcrlb_rmse_m"] - large["pcrlb_rmse_m"]) < 1e-9


def test_a_candidate_beyond_the_sites_coordinate_limit_is_one_error_naming_its_row(tmp_path):
    """Before: x=1e300 was suggested (exit 0), its 301-digit x printed in the table; a site file refuses it."""
    cand = tmp_path / "c.csv"
    cand.write_text("x,y\n1,2\n1e300,3\n4,-2e6\n")
    out = tmp_path / "plan.json"
    line = one_error(run_uwb("plan", "--site", SITE, "--candidates", cand, "--json", out))
    assert line == f"uwb: error: {cand}:3: x: coordinate 1e+300 is out of range (|x| <= 1e+06 m)"
    cand.write_text("x,y\n1,2\n4,-2e6\n")
    assert one_error(run_uwb("plan", "--site", SITE, "--candidates", cand)).endswith(
        f"{cand}:3: y: coordinate -2000000.0 is out of range (|x| <= 1e+06 m)")
    assert not out.exists()
