"""The Python API's arguments go through the CLI's own checks (red team, ninth round): a notebook user gets a
UwbError naming the file and the argument as the API spells it, never an empty frame, a TypeError from deep
inside, or a bench report written over the bench's own log."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from tests.conftest import SAMPLES
from uwbcli import api
from uwbcli.errors import UwbError

SIM = SAMPLES / "sim"
LIAS = SAMPLES / "lias"


@pytest.fixture(scope="module")
def bench_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("apibench")
    for name in ("walk.csv", "site.json", "truth.csv"):
        shutil.copy(SIM / name, d / name)
    return d


def test_write_bench_report_refuses_the_benchs_inputs(bench_dir, monkeypatch):
    monkeypatch.chdir(bench_dir)
    result = api.bench("walk.csv", Path("site.json"), truth="truth.csv", methods="ils")
    log = (bench_dir / "walk.csv").read_bytes()
    for given in ("walk.csv", Path("./truth.csv"), str(bench_dir / "site.json")):
        with pytest.raises(UwbError, match="is the input"):
            api.write_bench_report(result, given)
    assert (bench_dir / "walk.csv").read_bytes() == log
    api.write_bench_report(result, Path("report.json"))  # anywhere else: written
    assert json.loads((bench_dir / "report.json").read_text())["log"] == "walk.csv"


def test_paths_are_str_or_pathlib_everywhere():
    frame = api.read_ranges(SIM / "walk.csv")
    assert frame.shape == (600, 6)
    assert api.localize(SIM / "walk.csv", SIM / "site.json", algo="ils").shape[0] == 600
    assert len(api.read_ranges([SIM / "walk.csv", str(SIM / "walk.mcap")])) == 1200


@pytest.mark.parametrize("log, message", [
    (SIM / "walk.csv", None),  # the frame itself, not a path
    ([], "log: no log given"),
    (None, "log: needs a file path (str or pathlib.Path), got NoneType"),
])
def test_a_log_that_is_not_a_path_is_one_error(log, message):
    if message is None:
        log, message = api.read_ranges(log), "log: needs a file path (str or pathlib.Path), got a DataFrame"
    with pytest.raises(UwbError) as err:
        api.localize(log, SIM / "site.json", algo="ils")
    assert str(err.value).startswith(message)


def test_no_epochs_is_the_clis_error_not_an_empty_frame(tmp_path):
    track = tmp_path / "t.mcap"
    from tests.conftest import run_uwb

    assert run_uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ils", "-o",
                   track).returncode == 0
    with pytest.raises(UwbError, match=f"^{track}: no epochs: the MCAP has no /uwb/ranges message"):
        api.localize(track, SIM / "site.json", algo="ils")
    with pytest.raises(UwbError, match=f"^{track}: no epochs"):
        api.read_ranges(track)
    with pytest.raises(UwbError, match=f"^{SIM / 'walk.mcap'}: no /uwb/track message"):
        api.read_track(SIM / "walk.mcap")
    assert len(api.read_track(track)) == 600


@pytest.mark.parametrize("height", [float("nan"), float("inf"), 1e9, "1"])
def test_tag_height_is_checked_as_the_clis(height):
    """The old API gave every row singular_geometry (and numpy warnings) for nan, inf and 1e9 on a 3D site."""
    with pytest.raises(UwbError, match=r"^tag_height: .* is not a height in metres"):
        api.localize(LIAS / "dynamic-ranges.csv", LIAS / "site.json", algo="ils", tag_height=height)


def test_messages_spell_the_apis_argument_names():
    with pytest.raises(UwbError, match="^smooth applies to the filter methods"):
        api.localize(SIM / "walk.csv", SIM / "site.json", algo="ils", smooth=True)
    with pytest.raises(UwbError, match="pass truth or path$"):
        api.bench(SIM / "walk.csv", SIM / "site.json", methods="ils")
    with pytest.raises(UwbError, match=r"^repeat: must be a whole number of runs, got 1\.5"):
        api.bench(SIM / "walk.csv", SIM / "site.json", truth=SIM / "truth.csv", methods="ils", repeat=1.5)
    with pytest.raises(UwbError, match="^max_gap: the truth tolerance must be a finite number"):
        api.bench(SIM / "walk.csv", SIM / "site.json", truth=SIM / "truth.csv", methods="ils", max_gap=float("nan"))
    with pytest.raises(UwbError, match="^algo: needs a method name"):
        api.localize(SIM / "walk.csv", SIM / "site.json", algo=None)  # type: ignore[arg-type]
    with pytest.raises(UwbError, match="^result: needs a BenchResult"):
        api.bench_table(None)  # type: ignore[arg-type]


def test_a_site_anchor_mismatch_names_the_log():
    with pytest.raises(UwbError, match=f"^{LIAS / 'dynamic-ranges.csv'}: the log has ranges to anchor"):
        api.localize(LIAS / "dynamic-ranges.csv", SIM / "site.json", algo="ils")
