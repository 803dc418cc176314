"""A block's MCAP messages built in bulk for :meth:`uwbcli.io.mcap_io.McapJsonWriter.write_body` (issue 18): a
message kind's JSON is a template's constant parts with each row's value texts (bytes) between them, joined by
``bytes.join`` over ``zip`` of the columns (C loops: no format parse, no str per message), each message after
:data:`HEAD`, the room its record head is written into; a block's messages are one join of the kinds' columns
in their order. (A zero-padded byte matrix squeezed by numpy, as :mod:`uwbcli.io.track_text` makes a CSV block,
costs 3 ns a byte here: 3 us an epoch for 1 kB of JSON, more than this whole build.)"""

from __future__ import annotations

from array import array
from itertools import repeat
from typing import Any

from uwbcli.io.mcap_write_fast import RECORD_HEAD

HEAD = bytes(RECORD_HEAD)


def template(text: str, stand_ins: dict[str, str]) -> tuple[list[bytes], list[str]]:
    """A message's JSON ``text`` made with stand-in values cut at each stand-in's text (each must appear once):
    the constant parts between them and the names of the slots in their order."""
    for stand_in in stand_ins.values():
        if text.count(stand_in) != 1:
            raise RuntimeError(f"a message template: {stand_in} appears {text.count(stand_in)} times")
    order = sorted(stand_ins, key=lambda name: text.index(stand_ins[name]))
    parts, at = [], 0
    for name in order:
        start = text.index(stand_ins[name], at)
        parts.append(text[at:start].encode())
        at = start + len(stand_ins[name])
    parts.append(text[at:].encode())
    return parts, order


def messages(parts: list[bytes], slots: list[list[bytes]], head: bytes = HEAD) -> list[bytes]:
    """Each row's message, ``head`` first: ``parts[0] + slots[0][i] + parts[1] + ... + parts[-1]``."""
    if not slots:
        raise ValueError("a message template without slots")
    columns: list[Any] = [repeat(head + parts[0])]
    for part, slot in zip(parts[1:], slots):
        columns += [slot, repeat(part)] if part else [slot]
    return list(map(b"".join, zip(*columns)))


def join(parts: list[bytes], values: list[bytes], head: bytes = HEAD) -> bytes:
    """One message: :func:`messages` of one row (``values`` between ``parts`` by two slice assignments, one join:
    2x a chain of zips)."""
    pieces = [head, *parts, *values]
    pieces[1::2], pieces[2::2] = parts, values
    return b"".join(pieces)


def spread(n: int, rows: list[int], values: list[bytes]) -> list[bytes]:
    """A column of ``n`` rows: ``values`` at ``rows``, ``b""`` elsewhere."""
    if len(rows) == n:
        return values
    column = [b""] * n
    for row, value in zip(rows, values):
        column[row] = value
    return column


def block_body(columns: list[list[bytes]], first: bytes = b"") -> tuple[Any, Any]:
    """The records' room of a block's messages, row by row and in each row ``columns`` in order (``b""``: no
    message), after ``first``: each column entry's length (row by row) and the body, a writable uint8 array."""
    import numpy as np

    width = len(columns)
    flat = [first] * (1 + width * len(columns[0]))
    for k, column in enumerate(columns):  # row by row: column k's entries at k + 1, k + 1 + width, ...
        flat[1 + k::width] = column
    lengths = np.frombuffer(array("q", list(map(len, flat))), np.int64)[1:]  # 2x np.fromiter's speed
    return lengths, np.frombuffer(bytearray().join(flat), np.uint8)  # joined in place: one copy


def places(values: list[str]) -> dict[str, list[int]]:
    """Where each value is in ``values`` (keys in the order of their first place)."""
    if len(set(values)) <= 1:
        return {values[0]: list(range(len(values)))} if values else {}
    out: dict[str, list[int]] = {}
    for k, value in enumerate(values):
        out.setdefault(value, []).append(k)
    return out
