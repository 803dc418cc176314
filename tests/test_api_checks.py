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


def test_write_bench_report_finds_the_inputs_after_a_chdir(bench_dir, monkeypatch):
    """Before: the result kept 'walk.csv' relative, so from sub/ '../walk.csv' was not seen as the log: replaced."""
    monkeypatch.chdir(bench_dir)
    result = api.bench("walk.csv", "site.json", truth="truth.csv", methods="ils")
    log = (bench_dir / "walk.csv").read_bytes()
    (bench_dir / "sub").mkdir(exist_ok=True)
    monkeypatch.chdir(bench_dir / "sub")
    for given in ("../walk.csv", "../truth.csv"):
        with pytest.raises(UwbError, match="is the input"):
            api.write_bench_report(result, given)
    assert (bench_dir / "walk.csv").read_bytes() == log
    assert result.log == "walk.csv"  # named as given in the report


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
    with pytest.raises(UwbError, match=r"^max_gap: must be 0\.\.1e\+07 seconds, got nan"):
        api.bench(SIM / "walk.csv", SIM / "site.json", truth=SIM / "truth.csv", methods="ils", max_gap=float("nan"))
    with pytest.raises(UwbError, match="^algo: needs a method name"):
        api.localize(SIM / "walk.csv", SIM / "site.json", algo=None)  # type: ignore[arg-type]
    with pytest.raises(UwbError, match="^result: needs a BenchResult"):
        api.bench_table(None)  # type: ignore[arg-type]


def test_a_site_anchor_mismatch_names_the_log():
    with pytest.raises(UwbError, match=f"^{LIAS / 'dynamic-ranges.csv'}: the log has ranges to anchor"):
        api.localize(LIAS / "dynamic-ranges.csv", SIM / "site.json", algo="ils")


@pytest.mark.parametrize("call", [
    lambda w: api.read_ranges([w, w]),
    lambda w: api.localize([w, f"./{w}"], "site.json", algo="ils"),
    lambda w: api.bench([w, Path(w)], "site.json", truth="truth.csv", methods="ils"),
])
def test_a_log_named_twice_is_the_clis_error_not_its_epochs_twice(call, bench_dir, monkeypatch):
    """Before: 1,200 rows (bench: matched=1200) from the 600 epochs of walk.csv named twice."""
    monkeypatch.chdir(bench_dir)
    with pytest.raises(UwbError, match=r"walk\.csv: given twice \(also as walk\.csv\)$"):
        call("walk.csv")


@pytest.mark.parametrize("kwargs, message", [
    ({"truth": SIM / "truth.csv", "path": SIM / "path.csv"}, "^give truth or path, not both$"),
    ({"path": SIM / "path.csv", "max_gap": 0.1}, "^max_gap is the time tolerance of a truth trajectory"),
    ({"max_gap": 0.1}, "^max_gap is the time tolerance"),
    ({"truth": SIM / "truth.csv", "methods": None}, "^methods: needs \"all\", a comma list or a list"),
    ({"truth": SIM / "truth.csv", "methods": 5}, "^methods: needs \"all\""),
    ({"truth": SIM / "truth.csv", "methods": []}, "^methods: names no method"),
    ({"truth": SIM / "truth.csv", "methods": ["ils", "bogus"]}, "^methods: unknown method 'bogus'"),
    ({"truth": SIM / "truth.csv", "repeat": 10**6}, r"^repeat: must be 1\.\.1000 timed runs, got 1000000$"),
    ({"truth": SIM / "truth.csv", "repeat": 0}, r"^repeat: must be 1\.\.1000"),
    ({"truth": SIM / "truth.csv", "max_gap": "1"}, r"^max_gap: must be a number of seconds, got '1'$"),
    ({"truth": SIM / "truth.csv", "max_gap": True}, r"^max_gap: must be a number of seconds, got True$"),
    ({"truth": SIM / "truth.csv", "max_gap": 1e30}, r"^max_gap: must be 0\.\.1e\+07 seconds, got 1e\+30$"),
    ({"truth": SIM / "truth.csv", "max_gap": -1.0}, r"^max_gap: must be 0\.\.1e\+07 seconds, got -1\.0$"),
    ({"truth": SIM / "truth.csv", "smooth": "no"}, r"^smooth: must be True or False, got 'no'$"),
    ({"truth": SIM / "truth.csv", "smooth": 1}, r"^smooth: must be True or False, got 1$"),
])
def test_bench_choices_are_the_clis_job(kwargs, message):
    """Before: truth and path scored against truth, max_gap with a path ignored, methods=None a TypeError,
    repeat=10**6 accepted (the CLI: 1..1000); max_gap="1" taken as 1 s, 1e30 accepted (the CLI: 0..1e7) and
    smooth="no" as true."""
    with pytest.raises(UwbError, match=message):
        api.bench(SIM / "walk.csv", SIM / "site.json", **{"methods": "ils", **kwargs})


@pytest.mark.parametrize("call", [
    lambda: api.read_ranges("a\0b"),
    lambda: api.read_track(Path("a\0b")),
    lambda: api.localize(SIM / "walk.csv", "a\0b", algo="ils"),
    lambda: api.bench(SIM / "walk.csv", SIM / "site.json", truth=b"t\0.csv", methods="ils"),
    lambda: api.read_calibration("a\0b"),
    lambda: api.read_bench_report("a\0b"),
])
def test_a_nul_byte_in_a_path_is_one_error(call):
    """Before: ValueError: embedded null byte, from open()."""
    with pytest.raises(UwbError, match=r"^[a-z]+: a path cannot hold a NUL byte"):
        call()


@pytest.mark.parametrize("smooth", ["no", 0, None])
def test_localize_smooth_is_a_bool(smooth):
    """Before: smooth="no" smoothed the track (any truthy value did), smooth=0 and None did not, silently."""
    with pytest.raises(UwbError, match=rf"^smooth: must be True or False, got {smooth!r}$"):
        api.localize(SIM / "walk.csv", SIM / "site.json", algo="ekf", smooth=smooth)


def test_a_numpy_max_gap_is_a_number():
    """A numpy scalar is a number of seconds as a float is (np.int64 and np.float32 are not Python floats)."""
    import numpy as np

    for value in (np.int64(1), np.float32(0.5)):
        result = api.bench(SIM / "walk.csv", SIM / "site.json", truth=SIM / "truth.csv", methods="ils",
                           max_gap=value)
        assert [m.name for m in result.methods] == ["ils"]


@pytest.mark.parametrize("call, name", [
    (lambda f: api.localize(SIM / "walk.csv", f, algo="ils"), "site"),
    (lambda f: api.bench(SIM / "walk.csv", SIM / "site.json", truth=f, methods="ils"), "truth"),
    (lambda f: api.localize(SIM / "walk.csv", SIM / "site.json", algo="ils", calibration=f), "calibration"),
])
def test_a_dataframe_given_for_a_file_names_that_file_not_the_log(call, name):
    """Before: 'site: needs a file path ..., got a DataFrame (the API reads files: give the log's path)'."""
    frame = api.read_ranges(SIM / "walk.csv")
    with pytest.raises(UwbError) as err:
        call(frame)
    assert str(err.value) == (f"{name}: needs a file path (str or pathlib.Path), got a DataFrame (the API reads "
                              f"files: give the {name} file's path)")


def test_a_numpy_whole_number_is_a_repeat():
    """A notebook's repeat from numpy (np.int64(2)) was 'repeat: must be a whole number of runs, got np.int64(2)'."""
    import numpy as np

    result = api.bench(SIM / "walk.csv", SIM / "site.json", truth=SIM / "truth.csv", methods="ils",
                       repeat=np.int64(2))
    assert result.repeat == 2 and type(result.repeat) is int
    with pytest.raises(UwbError, match=r"^repeat: must be a whole number of runs, got np\.float64\(2\.0\)"):
        api.bench(SIM / "walk.csv", SIM / "site.json", truth=SIM / "truth.csv", methods="ils",
                  repeat=np.float64(2.0))


def test_localize_gives_the_warnings_the_cli_prints(tmp_path):
    """api.localize said nothing where `uwb localize` warns: a log cut short (its last line without a line end),
    9 gaps over 5 s, a site's collinear anchors. Each is a UwbWarning and in the frame's attrs["warnings"]."""
    import warnings

    from uwbcli.errors import UwbWarning

    log = tmp_path / "cal.csv"
    log.write_text((SIM / "calibration" / "calibration.csv").read_text().rstrip("\n"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        track = api.localize(log, SIM / "site.json", algo="ils")
    said = track.attrs["warnings"]
    assert [str(w.message) for w in caught if w.category is UwbWarning] == said
    assert f"{log}: the last line has no line end: if the file was cut short (a crash, a copy in progress) its " \
           "last row's numbers may be cut too (check it, or delete the row)" in said
    assert f"{log}: 9 gap(s) longer than 5 s (largest 20.1 s, first at t=1765584006.899)" in said
    site = tmp_path / "line.json"
    site.write_text(json.dumps({"anchors": {"A0": [0, 0], "A1": [5, 0], "A2": [10, 0]}}))
    with pytest.warns(UwbWarning, match="are collinear"):
        api.localize(SIM / "walk.csv", site, algo="ils")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean log: no warning at all
        assert api.localize(SIM / "walk.csv", SIM / "site.json", algo="ils").attrs["warnings"] == []

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        api.bench(log, SIM / "site.json", path=SIM / "path.csv", methods="ils")
    said = [str(w.message) for w in caught if w.category is UwbWarning]
    assert any("the last line has no line end" in line for line in said), said
    assert "9 gap(s) longer than 5 s (largest 20.1 s, first at t=1765584006.899)" in said  # as `uwb bench` says
    with pytest.warns(UwbWarning, match="last line has no line end"):
        assert len(api.read_ranges(log).attrs["warnings"]) == 1


def test_a_warning_names_the_callers_line(tmp_path):
    """A UwbWarning points at the user's call (as numpy's and pandas' do), not at api.py's error wrapper (it said
    uwbcli/api.py line 59 for localize, bench and read_ranges alike): a notebook names the cell's line, and
    ``filterwarnings(..., module=...)`` matches the caller's module."""
    import inspect
    import warnings

    log = tmp_path / "cut.csv"
    log.write_text((SIM / "walk.csv").read_text().rstrip("\n"))
    calls = [lambda: api.localize(log, SIM / "site.json", algo="ils"),
             lambda: api.bench(log, SIM / "site.json", path=SIM / "path.csv", methods="ils"),
             lambda: api.read_ranges(log)]
    for call in calls:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            call()
        assert [(w.filename, w.lineno) for w in caught] == [(__file__, inspect.getsourcelines(call)[1])]


def test_a_calibration_fitted_on_another_site_is_warned_as_the_cli_does(tmp_path):
    """`uwb localize/bench --calibration` warns a table fitted on another site (its site's sha256 differs); the API
    said nothing (the CLI's other warnings were UwbWarnings since 2428387, this one was not)."""
    from tests.conftest import run_uwb
    from uwbcli.errors import UwbWarning

    cal = tmp_path / "cal.json"
    made = run_uwb("calibrate", SIM / "calibration" / "calibration.csv", "--site", SIM / "site.json", "-o", cal)
    assert made.returncode == 0, made.stderr
    site = tmp_path / "site.json"
    site.write_text(json.dumps(json.loads((SIM / "site.json").read_text()), indent=4))  # the same anchors, reformatted
    cli = run_uwb("localize", SIM / "walk.csv", "--site", site, "--calibration", cal, "--algo", "ils-c", "-o", "-")
    said = [line.removeprefix("uwb: warning: ") for line in cli.stderr.decode().splitlines() if "warning" in line]
    assert len(said) == 1 and "fitted on another site" in said[0]
    with pytest.warns(UwbWarning) as caught:
        track = api.localize(SIM / "walk.csv", site, algo="ils-c", calibration=cal)
    assert [str(w.message) for w in caught] == track.attrs["warnings"] == said
    with pytest.warns(UwbWarning) as caught:
        api.bench(SIM / "walk.csv", site, methods="ils-c", truth=SIM / "truth.csv", calibration=cal)
    assert [str(w.message) for w in caught] == said
