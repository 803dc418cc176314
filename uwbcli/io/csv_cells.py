"""A plain CSV chunk's cells found and converted with numpy, from its bytes (issue 18): the separators' positions
give every cell's start and end, a number column's digits become its values by integer arithmetic, a text
column's distinct cells become strings once each. Used by :mod:`uwbcli.io.rangelog_csv` on a chunk it has found
printable ASCII with no blank and no quote; every function answers None where it is not sure (a caller then takes
the string way, which knows every rule).

Exact by construction: a cell that is an optional ``-``, digits and at most one ``.`` (at least one digit, at most
:data:`MAX_DIGITS` of them) is ``m / 10**f`` with ``m`` its digits as a whole number and ``f`` the number of
digits after the dot. When ``m < 2**53`` both are doubles exactly (``10**f`` up to 1e22 is), and IEEE division
rounds their exact quotient correctly: the double nearest the decimal, which is what ``float(text)`` (correctly
rounded) gives, bit for bit, ``-0`` included. Any other cell (an exponent, a ``+``, more digits) gives None.
"""

from __future__ import annotations

import numpy as np

MAX_DIGITS = 17  # digits of a cell converted here (m < 10**17 fits int64; m >= 2**53 is refused anyway)
_POW10 = 10 ** np.arange(MAX_DIGITS + 1, dtype=np.int64)
_POW10F = 10.0 ** np.arange(MAX_DIGITS + 1)  # exact doubles (10**22 is the last)
_NEWLINE, _COMMA, _MINUS, _DOT, _ZERO = 10, 44, 45, 46, 48
_HALF = 9  # digits of one float product in :func:`_whole` (below 10**9: exact sums)
_PLACES = 10.0 ** np.arange(_HALF - 1, -1, -1)  # 1e8 .. 1: a digit's place value (contiguous: BLAS takes it)
_DOT_WEIGHTS = np.stack([np.ones(MAX_DIGITS + 1), np.arange(MAX_DIGITS, -1, -1.0)], axis=1)  # count, places after


def cell_bounds(data: np.ndarray, rows: int, width: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(starts, ends) of every cell, (rows, width) arrays of byte offsets (a cell is ``data[start:end]``), when
    ``data`` (uint8, ending with a newline) is ``rows`` lines of ``width`` comma-separated cells; else None."""
    seps = np.flatnonzero((data == _COMMA) | (data == _NEWLINE))
    if len(seps) != rows * width:
        return None
    ends = seps.reshape(rows, width)
    kinds = data[ends]
    if not ((kinds[:, -1] == _NEWLINE).all() and (kinds[:, :-1] == _COMMA).all()):
        return None
    starts = np.empty_like(ends)
    starts.flat[0] = 0
    starts.flat[1:] = seps[:-1] + 1
    return starts, ends


def _cells(data: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A column's cells as an (n, widest) byte matrix, zero after each cell's end; the lengths."""
    lengths = ends - starts
    widest = int(lengths.max()) if len(lengths) else 0
    offsets = np.arange(widest)
    inside = offsets < lengths[:, None]
    chars = np.where(inside, np.take(data, starts[:, None] + offsets, mode="clip"), 0).astype(np.uint8)
    return chars, lengths


def _whole(digit: np.ndarray) -> np.ndarray:
    """Each row of (n, w) digit values (0-9, w <= 18) read as a whole number (int64), by float products of at
    most :data:`_HALF` digits (every partial sum a whole number below 2**53: exact in any order)."""
    width = digit.shape[1]
    low = digit[:, -_HALF:].astype(float) @ _PLACES[-min(width, _HALF):]
    if width <= _HALF:
        return low.astype(np.int64)
    high = digit[:, :-_HALF].astype(float) @ _PLACES[_HALF - width:]
    return high.astype(np.int64) * 10 ** _HALF + low.astype(np.int64)


def number_column(data: np.ndarray, starts: np.ndarray, ends: np.ndarray, empty_ok: bool) -> np.ndarray | None:
    """``float`` of each cell of a column (NaN for an empty one when ``empty_ok``), exactly (see the module), or
    None when a cell is not of the form converted here.

    The cells are taken right-aligned into an (n, widest) matrix, zeros in front (so that a byte's place value
    is its column's): ``a``, the cell read as a whole number with its dot and sign as zero digits, is
    ``i * 10**(f + 1) + r`` for integer part ``i`` and ``f`` decimals ``r``, so ``m = (a - r) / 10 + r``."""
    lengths = ends - starts
    widest = int(lengths.max()) if len(lengths) else 0
    if widest > MAX_DIGITS + 1:
        return None
    empty = lengths == 0
    if empty.any() and not empty_ok:
        return None
    if not widest:
        return np.full(len(lengths), np.nan)
    if int(ends.min()) < widest:  # a cell near the start: zeros in front, so that every window fits
        data, starts, ends = np.concatenate([np.zeros(widest, np.uint8), data]), starts + widest, ends + widest
    chars = np.lib.stride_tricks.sliding_window_view(data, widest)[ends - widest]  # right-aligned cells
    np.putmask(chars, np.arange(widest) < (widest - lengths)[:, None], _ZERO)
    digit = chars - np.uint8(_ZERO)
    odd = digit >= 10
    is_dot = chars == _DOT
    first = np.take(data, starts, mode="clip")
    negative = (first == _MINUS) & ~empty
    if np.count_nonzero(odd) != np.count_nonzero(is_dot) + np.count_nonzero(negative):
        return None  # a byte other than digits, dots and a leading minus (which is one of the odd bytes)
    dots, decimals = (is_dot.astype(float) @ _DOT_WEIGHTS[-widest:]).T  # exact: small whole numbers
    dots, decimals = dots.astype(np.int64), decimals.astype(np.int64)
    count = lengths - dots - negative
    if (dots > 1).any() or ((count == 0) & ~empty).any() or (count > MAX_DIGITS).any():
        return None
    digit[odd] = 0
    whole = _whole(digit)
    rest = whole % _POW10[decimals]  # no dot: no decimals, rest 0
    whole = np.where(dots == 1, (whole - rest) // 10 + rest, whole)
    if (whole >= 2 ** 53).any():
        return None
    values = whole.astype(float) / _POW10F[decimals]
    values[negative] = -values[negative]
    values[empty] = np.nan
    return values


def text_column(data: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> tuple[list[str], list[str]]:
    """A column's cells as strings (ASCII), and its distinct cells: each distinct cell decoded once."""
    chars, lengths = _cells(data, starts, ends)
    n = len(lengths)
    if not n:
        return [], []
    if (lengths == lengths[0]).all() and (chars == chars[0]).all():
        first = chars[0].tobytes().decode("ascii")
        return [first] * n, [first]
    keys = np.ascontiguousarray(chars).view(f"S{chars.shape[1]}").ravel()  # trailing zeros dropped: the cell
    distinct, index = np.unique(keys, return_inverse=True)
    names = [k.decode("ascii") for k in distinct.tolist()]
    return list(map(names.__getitem__, index.ravel().tolist())), names
