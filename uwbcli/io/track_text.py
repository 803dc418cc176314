"""A track block's CSV text built with numpy, a column at a time (issue 18): the bytes ``csv.writer`` writes with
the track's cell formatters (``repr`` for t, ``%.6f`` for numbers, ``%d`` for counts), for the rows where that
can be done exactly by integer arithmetic; :meth:`uwbcli.io.track.CsvTrackWriter.write_block` writes the
others its usual way.

Exact by construction: a number ``v`` with ``|v| < 1e6`` whose ``|v| * 1e6`` is farther than 4 ulps from a half (the
product's rounding, at most half an ulp, cannot change the nearest integer ``k``) is ``%.6f`` of ``k`` micro-units,
the sign from ``signbit`` (``-0.000000`` as printf writes it). A time ``t`` with ``|t| < 2**32`` (and 0 or at least
1e-4: below, ``repr`` writes an exponent) that is the double nearest to ``k / 10**6`` (``k / 1e6 == |t|``, a
correctly rounded division of exact values) has ``repr`` the decimal of ``k`` with its trailing zeros dropped (one
kept): such decimals are 1e-6 apart, more than t's ulp, so no other of six places or fewer reads back to ``t``.
Digits come from integer division by 100 (pairs of digits from a table). Text cells (tag, status) are whole ASCII
strings, no NUL, that need no quoting. A block is built as one (n, width) byte matrix with a zero byte wherever
nothing is written (a leading zero or sign not written, t's trailing zeros, a short text cell), and its text is the
matrix's bytes with the zero bytes deleted (``bytes.replace``).
"""

from __future__ import annotations

from itertools import islice
from typing import Any

import numpy as np

_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode("ascii"), np.uint16)  # "00".."99"
_PAIR_ZEROS = np.array([i % 10 == 0 for i in range(100)], np.int64)  # a non-zero pair's trailing zero (0 or 1)
_POW10 = 10 ** np.arange(19, dtype=np.int64)
_TIME_DIGITS = 10  # integer digits of a time below 2**32
COUNT_DIGITS = 16
TIME_WIDTH, COUNT_WIDTH = 1 + _TIME_DIGITS + 1 + 6, 1 + COUNT_DIGITS


def _digits(chars: np.ndarray, values: np.ndarray, count: int) -> list[np.ndarray]:
    """The ``count`` ASCII digits of non-negative int64 ``values`` (below 10**count), zero-padded, into
    ``chars[:, :count]``: two at a time, from a table of the hundred pairs. Returns the pairs' values, the
    last (least significant) first."""
    pairs = (count + 1) // 2
    out = np.empty((len(values), pairs), np.uint16)
    v = values
    low_first = []
    for j in range(pairs - 1, -1, -1):
        q = v // 100  # by a scalar: numpy divides without a division instruction
        r = v - q * 100
        out[:, j] = np.take(_PAIRS, r)
        low_first.append(r)
        v = q
    chars[:, :count] = out.view(np.uint8)[:, 2 * pairs - count:]
    return low_first


def _lead(chars: np.ndarray, values: np.ndarray, count: int) -> None:
    """Zero the leading zero digits of ``values`` in ``chars[:, :count]`` (the last digit stays)."""
    length = np.searchsorted(_POW10[1:count], values, side="right") + 1
    chars[:, :count] *= np.arange(count - 1, -1, -1) < length[:, None]


def _sign(chars: np.ndarray, negative: np.ndarray) -> None:
    chars[:, 0] = negative * np.uint8(45)


def fixed_digits(v: np.ndarray) -> int:
    """Integer digits (1 to 7) enough for ``%.6f`` of the values below 1e6 (the others are not exact anyway)."""
    a = np.abs(v)
    with np.errstate(invalid="ignore"):
        top = np.max(a, where=a < 1e6, initial=0.0)
    return len(str(int(np.rint(top * 1e6)) // 1_000_000))


def fixed6(chars: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``%.6f`` of each value into (n, 1 + digits + 7) ``chars``, ``digits`` integer digits (from the shape,
    :func:`fixed_digits`); where that is exact (see the module, and the integer part fits)."""
    digits = chars.shape[1] - 8
    a = np.abs(v)
    exact = a < 1e6  # False for NaN and inf too
    a = np.where(exact, a, 0.0)
    f = a * 1e6
    ulp = np.spacing(np.max(f, initial=0.0))  # at least each product's ulp
    exact &= np.abs(f - np.floor(f) - 0.5) > 4 * ulp  # the product's error is under half its ulp
    k = np.rint(f).astype(np.int64)
    whole = k // 1_000_000
    frac = k - whole * 1_000_000
    exact &= whole < _POW10[digits]
    whole = np.where(exact, whole, 0)
    _sign(chars, np.signbit(v))
    _digits(chars[:, 1:], whole, digits)
    _lead(chars[:, 1:], whole, digits)
    chars[:, 1 + digits] = 46
    _digits(chars[:, 2 + digits:], frac, 6)
    return exact


def time_repr(chars: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``repr`` of each time into (n, TIME_WIDTH) ``chars``; where that is exact (see the module)."""
    a = np.abs(t)
    exact = (a < 2.0 ** 32) & ((a >= 1e-4) | (a == 0.0))  # repr writes 1e-05 below 1e-4
    a = np.where(exact, a, 0.0)
    kf = np.rint(a * 1e6)
    exact &= kf / 1e6 == a
    k = kf.astype(np.int64)
    whole = k // 1_000_000
    frac = k - whole * 1_000_000
    _sign(chars, np.signbit(t))
    _digits(chars[:, 1:], whole, _TIME_DIGITS)
    _lead(chars[:, 1:], whole, _TIME_DIGITS)
    chars[:, 1 + _TIME_DIGITS] = 46
    p2, p1, p0 = _digits(chars[:, 2 + _TIME_DIGITS:], frac, 6)
    # the decimals up to the last non-zero one are kept, at least one: from the last non-zero pair's digits
    kept = np.where(p2 != 0, 6 - _PAIR_ZEROS[p2], np.where(p1 != 0, 4 - _PAIR_ZEROS[p1],
                                                             np.where(p0 != 0, 2 - _PAIR_ZEROS[p0], 1)))
    chars[:, 2 + _TIME_DIGITS:] *= np.arange(6) < kept[:, None]
    return exact


def count_text(chars: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``%d`` of each value into (n, COUNT_WIDTH) ``chars``; where that is exact (below 1e15)."""
    exact = np.abs(v) < 1e15
    k = np.trunc(np.where(exact, v, 0.0))
    _sign(chars, np.signbit(k) & (k != 0))  # %d of -0.5 is 0
    whole = np.abs(k).astype(np.int64)
    _digits(chars[:, 1:], whole, COUNT_DIGITS)
    _lead(chars[:, 1:], whole, COUNT_DIGITS)
    return exact


def text_cells(values: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    """Each string as a row of a (n, widest + 1) byte matrix (zeros after it), and where that is exact (an
    ASCII string with no NUL)."""
    code: dict[Any, int] = dict.fromkeys(values)  # type: ignore[assignment]
    for i, v in enumerate(code):
        code[v] = i
    texts = [u if isinstance(u, str) and u.isascii() and "\0" not in u else None for u in code]
    width = max(1, max((len(u) for u in texts if u is not None), default=1))
    table = np.zeros((len(texts), width + 1), np.uint8)
    for i, u in enumerate(texts):
        if u:
            table[i, :len(u)] = np.frombuffer(u.encode("ascii"), np.uint8)
    good = np.array([u is not None for u in texts], dtype=bool)
    rows = _codes(values, code)
    return np.take(table, rows, axis=0), good[rows]


def _codes(values: list[Any], code: dict[Any, int]) -> np.ndarray:
    """Each value's number in ``code`` (its distinct values, numbered in order): a few strings by comparing an
    object array with each, else a look-up per value."""
    if len(code) == 1:
        return np.zeros(len(values), np.int64)
    if len(code) <= 4 and all(type(u) is str for u in code):  # str == str: what the dict's keys match
        objects = np.array(values, dtype=object)
        rows = np.zeros(len(values), np.int64)
        for u, i in islice(code.items(), 1, None):
            rows[objects == u] = i
        return rows
    return np.fromiter(map(code.__getitem__, values), np.int64, len(values))


def block_cells(block: dict[str, Any], kinds: list[tuple[str, str]]) -> tuple[np.ndarray, np.ndarray]:
    """A block's lines as one (n, width) byte matrix (cells, commas, the newline; zeros where nothing is
    written), and the rows all of whose cells are exact. ``kinds``: (column, ``"text"``, ``"time"``,
    ``"count"`` or ``"fixed"``) in order; each run of fixed columns is made at once."""
    n = len(block["t"])
    parts: list[np.ndarray] = []
    exact = np.ones(n, dtype=bool)
    at = 0
    while at < len(kinds):
        kind = kinds[at][1]
        run = [kinds[at][0]]
        at += 1
        while kind == "fixed" and at < len(kinds) and kinds[at][1] == "fixed":
            run.append(kinds[at][0])
            at += 1
        if kind == "text":
            chars, cell_exact = text_cells(list(block[run[0]]))
        else:
            if kind == "fixed":
                values = np.stack([np.asarray(block[c], dtype=float) for c in run], axis=1).ravel()
                width = 8 + fixed_digits(values)
            else:
                values = np.asarray(block[run[0]], dtype=float)
                width = TIME_WIDTH if kind == "time" else COUNT_WIDTH
            chars = np.empty((n * len(run), width + 1), np.uint8)
            with np.errstate(invalid="ignore"):
                fmt = time_repr if kind == "time" else count_text if kind == "count" else fixed6
                cell_exact = fmt(chars[:, :width], values)
        exact &= cell_exact.reshape(n, len(run)).all(axis=1)
        chars[:, -1] = 44  # the comma after the cell; the last one a newline
        parts.append(chars.reshape(n, -1))
    chars = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
    chars[:, -1] = 10
    return chars, exact


def block_text(chars: np.ndarray) -> str:
    """The rows of a (n, width) byte matrix as text, its zero bytes deleted."""
    return chars.tobytes().replace(b"\0", b"").decode("ascii")
