"""Issue 14 items 5 and 11: every numeric option is a finite decimal within a documented range; anything else
is one usage line and exit 2 (never a traceback, a MemoryError or a silently accepted NaN)."""

from __future__ import annotations

import importlib
import math

import click
import pytest

from tests.conftest import SAMPLES
from uwbcli.cli.common import FiniteFloat, FiniteInt
from uwbcli.cli.main import SUBCOMMANDS

WALK, SITE = SAMPLES / "sim" / "walk.csv", SAMPLES / "sim" / "site.json"


def numeric_options():
    for name, (module, _) in SUBCOMMANDS.items():
        command = importlib.import_module(f"uwbcli.cli.{module}").command
        for param in command.params:
            if isinstance(param.type, (click.types.FloatParamType, click.types.IntParamType)):
                yield name, param


def test_every_numeric_option_is_finite_and_bounded():
    found = list(numeric_options())
    assert len(found) > 40
    for name, param in found:
        where = f"uwb {name} {param.opts[0]}"
        assert isinstance(param.type, (FiniteFloat, FiniteInt)), where
        lo, hi = param.type.min, param.type.max
        assert lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi), where
        assert "<" in param.type._describe_range(), where  # the range click prints in --help


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e200", "1_000", "0x10", "1" * 80])
def test_bad_values_of_every_numeric_option_are_usage_errors(value):
    for name, param in numeric_options():
        ctx = click.Context(click.Command(name))
        with pytest.raises(click.BadParameter):
            param.type.convert(value, param, ctx)


@pytest.mark.parametrize("args", [
    ["localize", WALK, "--site", SITE, "--algo", "ekf-c", "--velocity-sigma", "1e200"],
    ["localize", WALK, "--site", SITE, "--algo", "ekf-c", "--gate", "nan"],
    ["localize", WALK, "--site", SITE, "--algo", "ils", "--range-sigma", "1_000"],
    ["localize", WALK, "--site", SITE, "--algo", "ils", "--channel-sigma", "0.4"],
    ["localize", WALK, "--site", SITE, "--algo", "ils", "--channel-sigma", "-0.1,0"],
    ["localize", WALK, "--site", SITE, "--algo", "ils", "--channel-sigma", "nan,0"],
    ["localize", WALK, "--site", SITE, "--algo", "ils", "--channel-sigma", "0.4,1.5"],
    ["bench", WALK, "--site", SITE, "--channel-sigma", "a,b"],
    ["bench", "--simulate", "--duration", "1e12"],
    ["bench", "--simulate", "--duration", "nan"],
    ["bench", "--simulate", "--duration", "1000000", "--rate", "100"],  # 1e8 epochs: refused, not a MemoryError
    ["bench", "--simulate", "--fail-above", "rmse_m=nan"],
    ["bench", "--simulate", "--fail-above", "rmse_m=1_0"],
    ["simulate", "--out-dir", "OUT", "--duration", "inf"],
    ["simulate", "--out-dir", "OUT", "--seed", "1_0"],
    ["simulate", "--out-dir", "OUT", "--gap", "nan:3"],
    ["record", "--input", "CAP", "-o", "OUT/x.mcap", "--start", "nan"],
    ["record", "--input", "CAP", "-o", "OUT/x.mcap", "--start", "inf"],
    ["record", "--input", "CAP", "-o", "OUT/x.mcap", "--start", "1e19"],
    ["record", "--input", "CAP", "-o", "OUT/x.mcap", "--date", "2600-01-01"],
    ["record", "--input", "CAP", "-o", "OUT/x.mcap", "--period", "inf"],
    ["plan", "--site", SITE, "--cell", "nan"],
])
def test_bad_options_exit_2_with_one_line(uwb, tmp_path, args):
    cap = tmp_path / "cap.txt"
    cap.write_bytes(b"mc 0f 00000001 00000002 00000003 00000004 0001 01 00001000 t0:0\r\n")
    args = [str(a).replace("OUT", str(tmp_path)).replace("CAP", str(cap)) for a in args]
    r = uwb(*args)
    err = r.stderr.decode()
    assert r.returncode == 2, err
    assert "Traceback" not in err and "Error: Invalid value" in err, err
    assert not (tmp_path / "x.mcap").exists()


def test_collinear_site_warns_and_no_numpy_warning_reaches_stderr(uwb, tmp_path):
    site = tmp_path / "line.json"
    site.write_text('{"anchors": {"A0": [0, 0], "A1": [5, 0], "A2": [10, 0]}}')
    r = uwb("localize", WALK, "--site", site, "--algo", "ils", "-o", tmp_path / "t.csv")
    err = r.stderr.decode()
    assert r.returncode == 0 and "uwb: warning: anchors A0, A1, A2 are collinear" in err, err
    log = tmp_path / "w.csv"
    log.write_text("t,tag,A0,A1,A2\n1,T0,0,0,0\n3,T0,1,,\n4,T0,5,5,5\n5,T0,1e5,1,1\n")
    for method in ("ils", "ds", "ekf-c"):
        r = uwb("localize", log, "--site", SITE, "--algo", method, "-o", tmp_path / "t.csv")
        assert "RuntimeWarning" not in r.stderr.decode() and "Traceback" not in r.stderr.decode()


@pytest.mark.parametrize("option", ["--tag", "--point"])
def test_record_id_options_are_checked(uwb, tmp_path, option):
    cap = tmp_path / "cap.txt"
    cap.write_bytes(b"mc 0f 00000001 00000002 00000003 00000004 0001 01 00001000 t0:0\r\n")
    r = uwb("record", "--input", cap, option, "../../x", "-o", tmp_path / "x.mcap")
    assert r.returncode == 2 and "is not valid" in r.stderr.decode()
    assert not (tmp_path / "x.mcap").exists()


def test_gate_off_switches_the_default_gate_off(uwb, tmp_path):
    """The filters gate by default; `--gate off` is the documented way to run them ungated (issue 13): with a
    +10 m burst on A1 the gated and the ungated tracks differ, and a number must be finite (`inf` is refused)."""
    sim = tmp_path / "sim"
    assert uwb("simulate", "-d", sim, "--spike-burst", "A1:20:0.5").returncode == 0
    args = ["localize", sim / "walk.csv", "--site", sim / "site.json", "--algo", "ekf-c"]
    gated, off = uwb(*args, "-o", tmp_path / "a.csv"), uwb(*args, "--gate", "off", "-o", tmp_path / "b.csv")
    assert gated.returncode == 0 and off.returncode == 0, off.stderr.decode()
    assert (tmp_path / "a.csv").read_text() != (tmp_path / "b.csv").read_text()
    assert "rejected" not in (tmp_path / "b.csv").read_text().splitlines()[0]
    assert uwb(*args, "--gate", "inf").returncode == 2
