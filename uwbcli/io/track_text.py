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

_DIGITS = 7  # integer digits of a number below 1e6 (rounded up to 1,000,000)
_TIME_DIGITS = 10  # integer digits of a time below 2**32
FIXED_WIDTH, TIME_WIDTH, COUNT_WIDTH = 1 + _DIGITS + 1 + 6, 1 + _TIME_DIGITS + 1 + 6, 1 + 16


def _digits(chars: np.ndarray, mask: np.ndarray, values: np.ndarray, count: int, lead: bool) -> None:
    """The ASCII digits of non-negative integer-valued float ``values`` (below 10**count, below 2**53) into
    ``chars[:, :count]``, most significant first, zero-padded; ``mask`` keeps them all, or (``lead``) from the
    first non-zero one (the last always). Float arithmetic: exact for whole numbers of this size."""
    powers = 10.0 ** np.arange(count - 1, -1, -1)
    scaled = np.floor(values[:, None] / powers)
    chars[:, :count] = scaled - np.floor(scaled / 10.0) * 10.0 + 48.0
    if lead:
        mask[:, :count] = scaled >= 1.0
        mask[:, count - 1] = True
    else:
        mask[:, :count] = True


def _sign(chars: np.ndarray, mask: np.ndarray, v: np.ndarray) -> None:
    chars[:, 0] = 45
    mask[:, 0] = np.signbit(v)


def fixed6(chars: np.ndarray, mask: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``%.6f`` of each value into (n, FIXED_WIDTH) ``chars`` and ``mask``; where that is exact (see the module)."""
    a = np.abs(v)
    exact = a < 1e6  # False for NaN and inf too
    a = np.where(exact, a, 0.0)
    f = a * 1e6
    exact &= np.abs(f - np.floor(f) - 0.5) > 4 * np.spacing(f)  # the product's error is under half its ulp
    k = np.rint(f)
    whole = np.floor(k / 1e6)
    _sign(chars, mask, v)
    _digits(chars[:, 1:], mask[:, 1:], whole, _DIGITS, True)
    chars[:, 1 + _DIGITS] = 46
    mask[:, 1 + _DIGITS] = True
    _digits(chars[:, 2 + _DIGITS:], mask[:, 2 + _DIGITS:], k - whole * 1e6, 6, False)
    return exact


def time_repr(chars: np.ndarray, mask: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``repr`` of each time into (n, TIME_WIDTH) ``chars`` and ``mask``; where that is exact (see the module)."""
    a = np.abs(t)
    exact = a < 2.0 ** 32
    a = np.where(exact, a, 0.0)
    k = np.rint(a * 1e6)
    exact &= k / 1e6 == a
    whole = np.floor(k / 1e6)
    _sign(chars, mask, t)
    _digits(chars[:, 1:], mask[:, 1:], whole, _TIME_DIGITS, True)
    chars[:, 1 + _TIME_DIGITS] = 46
    mask[:, 1 + _TIME_DIGITS] = True
    frac_chars, frac_mask = chars[:, 2 + _TIME_DIGITS:], mask[:, 2 + _TIME_DIGITS:]
    _digits(frac_chars, frac_mask, k - whole * 1e6, 6, False)
    nonzero = frac_chars != 48  # the decimals up to the last non-zero one are kept, at least one
    last = np.where(nonzero.any(axis=1), 5 - np.argmax(nonzero[:, ::-1], axis=1), 0)
    frac_mask[:] = np.arange(6)[None, :] <= last[:, None]
    return exact


def count_text(chars: np.ndarray, mask: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``%d`` of each value into (n, COUNT_WIDTH) ``chars`` and ``mask``; where that is exact (below 1e15)."""
    exact = np.abs(v) < 1e15
    k = np.trunc(np.where(exact, v, 0.0))
    _sign(chars, mask, k)
    mask[:, 0] &= k != 0  # %d of -0.5 is 0
    _digits(chars[:, 1:], mask[:, 1:], np.abs(k), 16, True)
    return exact


def text_width(values: list[Any]) -> int:
    return max(1, max((len(u) for u in set(values) if isinstance(u, str)), default=1))


def text_cells(chars: np.ndarray, mask: np.ndarray, values: list[Any]) -> np.ndarray:
    """Each string into (n, text_width) ``chars`` and ``mask``; where that is exact (an ASCII string)."""
    code: dict[Any, int] = {}
    for v in values:
        if v not in code:
            code[v] = len(code)
    texts = [u if isinstance(u, str) and u.isascii() else None for u in code]
    width = chars.shape[1]
    table = np.zeros((len(texts), width), np.uint8)
    for i, u in enumerate(texts):
        if u:
            table[i, :len(u)] = np.frombuffer(u.encode("ascii"), np.uint8)
    lengths = np.array([len(u) if u is not None else 0 for u in texts], dtype=np.int64)
    good = np.array([u is not None for u in texts], dtype=bool)
    rows = (np.zeros(len(values), np.int64) if len(code) == 1
            else np.fromiter((code[v] for v in values), np.int64, len(values)))
    chars[:] = np.take(table, rows, axis=0)
    mask[:] = np.arange(width)[None, :] < lengths[rows][:, None]
    return good[rows]


def block_text(chars: np.ndarray, mask: np.ndarray) -> str:
    """The kept bytes of rows of a (n, width) matrix as text."""
    return chars[mask].tobytes().decode("ascii")
