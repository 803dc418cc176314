"""A track block's CSV text built with numpy, a column at a time (issue 18): the bytes ``csv.writer`` writes with
the track's cell formatters (``repr`` for t, ``%.6f`` for numbers, ``%d`` for counts), for the rows where that
can be done exactly by integer arithmetic; :meth:`uwbcli.io.track.CsvTrackWriter.write_block` writes the
others its usual way.

Exact by construction: a number ``v`` with ``|v| < 1e6`` whose ``|v| * 1e6`` is farther than 4 ulps from a
half (the product's rounding, at most half an ulp, cannot change the nearest integer ``k``) is ``%.6f`` of
``k`` micro-units, the sign from ``signbit`` (``-0.000000`` as printf writes it). A time ``t`` with
``|t| < 2**32`` that is the double nearest to ``k / 10**6`` (``k / 1e6 == |t|``, a correctly rounded division
of exact values) has ``repr`` the decimal of ``k`` with its trailing zeros dropped (one kept): such decimals are
1e-6 apart, more than t's ulp, so no other of six places or fewer reads back to ``t``. Digits come from float
division of whole numbers below 2**53, exact at these sizes. Text cells (tag, status) are whole ASCII strings
that need no quoting.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode("ascii"), np.uint16)  # "00".."99"
_POW10 = 10 ** np.arange(19, dtype=np.int64)
_TIME_DIGITS = 10  # integer digits of a time below 2**32
COUNT_DIGITS = 16


def _digits(chars: np.ndarray, values: np.ndarray, count: int) -> None:
    """The ``count`` ASCII digits of non-negative int64 ``values`` (below 10**count), zero-padded, into
    ``chars[:, :count]``: two at a time, from a table of the hundred pairs."""
    pairs = (count + 1) // 2
    out = np.empty((len(values), pairs), np.uint16)
    v = values
    for j in range(pairs - 1, -1, -1):
        v, r = np.divmod(v, 100)
        out[:, j] = _PAIRS[r]
    chars[:, :count] = out.view(np.uint8)[:, 2 * pairs - count:]


def _lead(mask: np.ndarray, values: np.ndarray, count: int) -> None:
    """``mask[:, :count]`` keeps the digits of ``values`` from the first non-zero one (the last always)."""
    length = np.searchsorted(_POW10[1:count], values, side="right") + 1
    mask[:, :count] = np.arange(count - 1, -1, -1) < length[:, None]


def _sign(chars: np.ndarray, mask: np.ndarray, v: np.ndarray) -> None:
    chars[:, 0] = 45
    mask[:, 0] = np.signbit(v)


def fixed_digits(v: np.ndarray) -> int:
    """Integer digits (1 to 7) enough for ``%.6f`` of the values below 1e6 (the others are not exact anyway)."""
    a = np.abs(v)
    with np.errstate(invalid="ignore"):
        top = np.max(a, where=a < 1e6, initial=0.0)
    return len(str(int(np.rint(top * 1e6)) // 1_000_000))


def fixed6(chars: np.ndarray, mask: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``%.6f`` of each value into (n, 1 + digits + 7) ``chars`` and ``mask``, ``digits`` integer digits (from
    the shape, :func:`fixed_digits`); where that is exact (see the module, and the integer part fits)."""
    digits = chars.shape[1] - 8
    a = np.abs(v)
    exact = a < 1e6  # False for NaN and inf too
    a = np.where(exact, a, 0.0)
    f = a * 1e6
    exact &= np.abs(f - np.floor(f) - 0.5) > 4 * np.spacing(f)  # the product's error is under half its ulp
    k = np.rint(f).astype(np.int64)
    whole, frac = np.divmod(k, 1_000_000)
    exact &= whole < _POW10[digits]
    whole = np.where(exact, whole, 0)
    _sign(chars, mask, v)
    _digits(chars[:, 1:], whole, digits)
    _lead(mask[:, 1:], whole, digits)
    chars[:, 1 + digits] = 46
    mask[:, 1 + digits:] = True
    _digits(chars[:, 2 + digits:], frac, 6)
    return exact


def time_repr(chars: np.ndarray, mask: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``repr`` of each time into (n, TIME_WIDTH) ``chars`` and ``mask``; where that is exact (see the module)."""
    a = np.abs(t)
    exact = a < 2.0 ** 32
    a = np.where(exact, a, 0.0)
    kf = np.rint(a * 1e6)
    exact &= kf / 1e6 == a
    whole, frac = np.divmod(kf.astype(np.int64), 1_000_000)
    _sign(chars, mask, t)
    _digits(chars[:, 1:], whole, _TIME_DIGITS)
    _lead(mask[:, 1:], whole, _TIME_DIGITS)
    chars[:, 1 + _TIME_DIGITS] = 46
    mask[:, 1 + _TIME_DIGITS] = True
    _digits(chars[:, 2 + _TIME_DIGITS:], frac, 6)
    # the decimals up to the last non-zero one are kept, at least one: 6 minus the trailing zeros of frac
    zeros = np.zeros(len(frac), np.int64)
    for p in range(1, 6):
        zeros += frac % _POW10[p] == 0
    mask[:, 2 + _TIME_DIGITS:] = np.arange(6) < np.where(frac == 0, 1, 6 - zeros)[:, None]
    return exact


def count_text(chars: np.ndarray, mask: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``%d`` of each value into (n, COUNT_WIDTH) ``chars`` and ``mask``; where that is exact (below 1e15)."""
    exact = np.abs(v) < 1e15
    k = np.trunc(np.where(exact, v, 0.0))
    _sign(chars, mask, k)
    mask[:, 0] &= k != 0  # %d of -0.5 is 0
    whole = np.abs(k).astype(np.int64)
    _digits(chars[:, 1:], whole, COUNT_DIGITS)
    _lead(mask[:, 1:], whole, COUNT_DIGITS)
    return exact


TIME_WIDTH, COUNT_WIDTH = 1 + _TIME_DIGITS + 1 + 6, 1 + COUNT_DIGITS


def text_width(values: list[Any]) -> int:
    return max(1, max((len(u) for u in set(values) if isinstance(u, str)), default=1))


def text_cells(chars: np.ndarray, mask: np.ndarray, values: list[Any]) -> np.ndarray:
    """Each string into (n, text_width) ``chars`` and ``mask``; where that is exact (an ASCII string)."""
    code: dict[Any, int] = dict.fromkeys(values)  # type: ignore[assignment]
    for i, v in enumerate(code):
        code[v] = i
    texts = [u if isinstance(u, str) and u.isascii() else None for u in code]
    width = chars.shape[1]
    table = np.zeros((len(texts), width), np.uint8)
    for i, u in enumerate(texts):
        if u:
            table[i, :len(u)] = np.frombuffer(u.encode("ascii"), np.uint8)
    lengths = np.array([len(u) if u is not None else 0 for u in texts], dtype=np.int64)
    good = np.array([u is not None for u in texts], dtype=bool)
    rows = (np.zeros(len(values), np.int64) if len(code) == 1
            else np.fromiter(map(code.__getitem__, values), np.int64, len(values)))
    chars[:] = np.take(table, rows, axis=0)
    mask[:] = np.arange(width)[None, :] < lengths[rows][:, None]
    return good[rows]


def block_text(chars: np.ndarray, mask: np.ndarray) -> str:
    """The kept bytes of rows of a (n, width) matrix as text."""
    return chars[mask].tobytes().decode("ascii")
