"""The calibration table file (uwb-calibration/1): round trip, and one-line errors for malformed files."""

from __future__ import annotations

import json

import pytest

from uwbcli.calibrate import fit_calibration
from uwbcli.errors import UwbError
from uwbcli.io.calibration_file import calibration_to_dict, read_calibration, write_calibration
from uwbcli.model import CalibrationTable, ChannelCalibration, ErrorStats, RangeTable
from uwbcli.simulate import Scenario, simulate_calibration

DESIGN_EXAMPLE = {
    "format": "uwb-calibration/1",
    "model": "measured = (1 + scale_factor_error) * true + bias_m",
    "channels": [{"tag": "T0", "anchor": "A0", "scale_factor_error": 0.00744, "bias_m": 0.25933,
                  "samples": 712, "points": 10,
                  "before": {"mean_m": 0.2184, "std_m": 0.1138}, "after": {"mean_m": 0.0, "std_m": 0.1130}}],
    "common_bias_m": 0.41,
}


def test_design_example_reads(tmp_path):
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(DESIGN_EXAMPLE))
    cal = read_calibration(str(path))
    ch = cal.lookup("T0", "A0")
    assert ch.scale_factor_error == 0.00744 and ch.bias_m == 0.25933
    assert ch.samples == 712 and ch.points == 10
    assert ch.before == ErrorStats(0.2184, 0.1138) and ch.after == ErrorStats(0.0, 0.1130)
    assert cal.common_bias_m == 0.41
    assert calibration_to_dict(cal) == DESIGN_EXAMPLE


def test_fitted_table_round_trips_exactly(tmp_path):
    sim = simulate_calibration(Scenario(seed=4, tags=["T0", "T1"]))
    cal = fit_calibration(RangeTable.from_epochs(sim.epochs), sim.site, robust=True)
    path = str(tmp_path / "cal.json")
    write_calibration(cal, path)
    back = read_calibration(path)
    assert back == cal  # floats written with repr precision; extra keys (standard errors, method) kept
    assert back.extra["method"] == "huber"
    assert set(back.channels[0].extra) >= {"scale_factor_error_std", "bias_std_m", "downweighted"}
    assert not list(tmp_path.glob(".uwb-*"))  # the atomic write left no temp file


def test_write_is_atomic_on_failure(tmp_path):
    path = tmp_path / "cal.json"
    path.write_text("good")
    table = CalibrationTable([ChannelCalibration("T0", "A0", 0.0, 0.1, extra={"bad": object()})])
    with pytest.raises(TypeError):
        write_calibration(table, str(path))
    assert path.read_text() == "good"
    assert not list(tmp_path.glob(".uwb-*"))


def _channel(**changes):
    ch = dict(DESIGN_EXAMPLE["channels"][0])
    ch.update(changes)
    return ch


@pytest.mark.parametrize("doc, needle", [
    ([], "must be a JSON object"),
    ({**DESIGN_EXAMPLE, "format": "uwb-calibration/2"}, "format must be 'uwb-calibration/1'"),
    ({**DESIGN_EXAMPLE, "channels": []}, "channels: must be a non-empty list"),
    ({**DESIGN_EXAMPLE, "channels": ["T0-A0"]}, "channels[0]: must be an object"),
    ({**DESIGN_EXAMPLE, "channels": [_channel(tag="")]}, "channels[0].tag: must be a non-empty string"),
    ({**DESIGN_EXAMPLE, "channels": [_channel(), _channel()]}, "channel T0-A0 appears twice"),
    ({**DESIGN_EXAMPLE, "channels": [_channel(bias_m="0.3")]}, "channels[0].bias_m: '0.3' is not a finite"),
    ({**DESIGN_EXAMPLE, "channels": [_channel(scale_factor_error=-1.0)]}, "must be greater than -1"),
    ({**DESIGN_EXAMPLE, "channels": [_channel(samples="many")]}, "channels[0].samples: 'many' is not a non-negative"),
    ({**DESIGN_EXAMPLE, "channels": [_channel(points=2.5)]}, "channels[0].points: 2.5 is not a non-negative"),
    ({**DESIGN_EXAMPLE, "channels": [_channel(before={"mean_m": 1.0})]}, "channels[0].before.std_m"),
    ({**DESIGN_EXAMPLE, "common_bias_m": True}, "common_bias_m: True is not a finite number"),
])
def test_malformed_tables_give_one_line(tmp_path, doc, needle):
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(UwbError) as err:
        read_calibration(str(path))
    message = str(err.value)
    assert needle in message
    assert "\n" not in message and message.startswith(str(path))


def test_not_json_names_the_line(tmp_path):
    path = tmp_path / "cal.json"
    path.write_text('{\n "format": "uwb-calibration/1",\n "channels": [\n')
    with pytest.raises(UwbError, match=r"cal.json:\d+: not valid JSON"):
        read_calibration(str(path))


def test_nan_is_rejected(tmp_path):
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(DESIGN_EXAMPLE).replace("0.25933", "NaN"))
    with pytest.raises(UwbError, match="bias_m: nan is not a finite number"):
        read_calibration(str(path))


def test_missing_file(tmp_path):
    with pytest.raises(UwbError, match="no such file"):
        read_calibration(str(tmp_path / "absent.json"))
