"""``json_number_bytes`` (the MCAP writers' float texts) is exactly ``repr`` of each float (``null`` for NaN and
inf), the JSON encoder's text, with orjson's formatter (the ``json`` extra) and without it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.io import mcap_io


def _texts(values) -> list[str]:
    return [text.decode("ascii") for text in mcap_io.json_number_bytes(values)]


def _expected(values: list[float]) -> list[str]:
    return [json.dumps(v) if math.isfinite(v) else "null" for v in values]


@pytest.fixture(params=["orjson", "repr"])
def formatter(request, monkeypatch):
    """Both paths: orjson's (when installed) and ``repr`` (orjson missing)."""
    if request.param == "orjson":
        pytest.importorskip("orjson")
    else:
        monkeypatch.setattr(mcap_io, "_array_dumps", lambda: None)
    yield request.param


def test_orjson_is_used_when_installed():
    pytest.importorskip("orjson")
    assert mcap_io._array_dumps() is not None


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), max_size=50))
@examples(300, suppress_health_check=[HealthCheck.function_scoped_fixture])  # the fixture is per path only
def test_any_floats(formatter, values):
    assert _texts(np.array(values, dtype=float)) == _expected(values)


def test_millions_across_magnitudes(formatter):
    """Every magnitude from 1e-330 to 1e308 (the exponent forms at both ends of [1e-4, 1e16)), the values
    nearest each power of ten, integers, halves, and the track's kind of numbers (metres, epoch seconds)."""
    rng = np.random.default_rng(2026)
    n = 150_000 if formatter == "orjson" else 20_000
    parts = [rng.normal(0, 1, n) * 10.0 ** rng.integers(-330, 308, n), rng.normal(5, 3, n),
             1.7655e9 + rng.uniform(0, 3600, n).round(6), rng.integers(-2 ** 53, 2 ** 53, n).astype(float) / 2]
    powers = 10.0 ** np.arange(-8, 20, dtype=float)
    parts += [powers, np.nextafter(powers, 0), np.nextafter(powers, np.inf), -powers, [0.0, -0.0, 5e-324, 1e308]]
    values = np.concatenate(parts)
    with np.errstate(over="ignore"):
        values = values[np.isfinite(values)]
    assert _texts(values) == _expected(values.tolist())


def test_strided_and_list_input(formatter):
    grid = np.arange(12, dtype=float).reshape(3, 4) / 7
    assert _texts(grid[:, 1]) == _expected(grid[:, 1].tolist())
    assert _texts([0.5, math.nan, -math.inf]) == ["0.5", "null", "null"]
    assert _texts([]) == []


@given(st.lists(st.integers(-2 ** 63, 2 ** 63 - 1), max_size=50))
@examples(200, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_int_texts_and_the_bytes_form(formatter, values):
    """``json_int_bytes`` (Foxglove stamps' sec, nsec) is ``json.dumps`` of each int; ``json_number_bytes`` is
    the JSON texts as ASCII bytes."""
    assert mcap_io.json_int_bytes(np.array(values, dtype=np.int64)) == [json.dumps(v).encode() for v in values]
    floats = np.array(values, dtype=float) / 3
    assert mcap_io.json_number_bytes(floats) == [text.encode() for text in _expected(floats.tolist())]


def test_write_json_writes_null_for_a_number_that_is_not_finite(tmp_path) -> None:
    """hostile9 item 9: a survey's site file held "bias_sigma_m": NaN, which no JSON reader but Python's takes."""
    from uwbcli.io.jsonfile import read_json, write_json

    out = tmp_path / "doc.json"
    write_json({"a": float("nan"), "b": [1.5, float("inf"), {"c": -float("inf")}], "d": (2, float("nan"))}, str(out))
    doc = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(c))
    assert {k: doc[k] for k in "abd"} == {"a": None, "b": [1.5, None, {"c": None}], "d": [2, None]}
    assert read_json(str(out))[0]["a"] is None
