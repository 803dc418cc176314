"""An MCAP range log as :class:`RangeTable` chunks (issue 18): the ``/uwb/ranges`` epochs a chunk at a time, with
no Python object per epoch beyond its JSON dict.

What :func:`iter_mcap_range_tables` yields is exactly ``RangeTable.from_epochs`` over
:func:`uwbcli.io.rangelog.iter_mcap_epochs`, ``chunk`` epochs at a time (the anchor columns: every anchor seen
so far, in first-seen order), with the same errors at the same point of the stream (every epoch before a bad
message first, in a shorter chunk), the same damage, truncation and ``RangeLogInfo`` effects. How:

- each MCAP chunk's messages come undecoded (:func:`uwbcli.io.mcap_read.iter_mcap_payloads`); their JSON is
  read by orjson's ``loads`` of each (the ``json`` extra) where it gives ``json.loads``'s values, else in one
  string by json's C scanner, each value checked to end where its message ends (:func:`decode_payloads`),
  else message by message: the values (or the error) ``json.loads`` gives;
- a chunk whose every message is a plain good epoch (float t, ranges floats to anchors already checked, a tag
  already checked, optional fields of the right types) is checked column-wise (:func:`_plain_columns`); any
  other chunk goes message by message through :func:`uwbcli.io.epoch_fields.epoch_from_message`, the very
  checks (and error texts) of the per-epoch reader.
"""

from __future__ import annotations

import functools
import json
import math
import operator
from bisect import bisect_left
from collections.abc import Callable, Iterator
from itertools import chain
from typing import TYPE_CHECKING, Any, BinaryIO, NamedTuple, Protocol

from uwbcli.errors import UwbError
from uwbcli.io.epoch_fields import MAX_RANGE_M, MAX_TIME_S, epoch_from_message
from uwbcli.io.json_keys import first_duplicate
from uwbcli.io.mcap_read import (
    McapReadState,
    RawMessage,
    describe_message,
    duplicate_error,
    iter_mcap_payloads,
    not_json,
)
from uwbcli.io.schemas import RANGES_SCHEMA_NAME, TOPIC_RANGES
from uwbcli.io.timecheck import epoch_seq
from uwbcli.model import RangeTable

if TYPE_CHECKING:
    import numpy as np

_scan = json.decoder.JSONDecoder().scan_once  # type: ignore[attr-defined]  # json's C scanner: one value at an index of a string
_T, _TAG, _RANGES = (operator.itemgetter(k) for k in ("t", "tag", "ranges"))  # a column each: 2x zip(*rows)
_PAYLOAD = operator.itemgetter(3)  # a RawMessage's JSON bytes
_POINT, _RAW, _DEVICE = (operator.methodcaller("get", k) for k in ("point", "raw", "device"))
_NONE = type(None)
_INT64 = 1 << 63


class RangeLogInfoLike(Protocol):  # uwbcli.io.rangelog.RangeLogInfo (which imports this module)
    format: Any
    anchors: list[str]
    mcap: McapReadState

    def mcap_done(self, source: str) -> None: ...


_DIGITS = bytes(57 if 48 <= i <= 57 else 32 for i in range(256))  # a translate table: each digit to 9, else space
_LONG_RUN = b"9" * 19


def _long_digits(joined: bytes) -> bool:
    """Whether ``joined`` has 19 digits in a row: an integer orjson may read as a float (past 64 bits), or a long
    fraction (``re.search(rb"\\d{19}")``'s answer, 10x faster: translate and a substring search, both C)."""
    return _LONG_RUN in joined.translate(_DIGITS)



@functools.cache
def _orjson_loads() -> Callable[[bytes], Any] | None:
    """orjson's ``loads`` (the ``json`` extra), or None. Where it reads a text at all it gives ``json.loads``'s
    value, but for integers past 64 bits (a float: batches with 19 digits in a row skip it); it refuses what
    ``json.loads`` reads leniently (NaN, 1e400, lone surrogates, a BOM), and those batches take the scan."""
    try:
        import orjson
    except ImportError:
        return None
    return orjson.loads


def decode_payloads(batch: list[RawMessage], source: str) -> list[Any]:
    """The JSON value of each message of ``batch``: what ``json.loads`` of each gives, or its error for the first
    that is not JSON. Fast: orjson's ``loads`` of each (1.5x the scan below), else the payloads joined by commas,
    scanned in one ASCII string."""
    return _decoded(batch, source)[0]


def _decoded(batch: list[RawMessage], source: str) -> tuple[list[Any], list[bytes], bytes]:
    """:func:`decode_payloads`, the payloads, and the payloads joined by commas (what the duplicate-key count
    reads)."""
    payloads = list(map(_PAYLOAD, batch))
    joined = b",".join(payloads)
    loads = _orjson_loads()
    if loads is not None and not _long_digits(joined):
        try:
            return list(map(loads, payloads)), payloads, joined
        except ValueError:  # orjson.JSONDecodeError: json.loads may still read it, or say why not
            pass
    if joined.isascii():
        text, out, pos = joined.decode("ascii"), [], 0
        try:
            for payload in payloads:
                value, end = _scan(text, pos)
                pos += len(payload)
                if end != pos:  # a value ending inside the payload, or past it: not this payload's own value
                    break
                out.append(value)
                pos += 1
            else:
                return out, payloads, joined
        except (StopIteration, ValueError, RecursionError):
            pass
    values = []
    for m in batch:
        try:
            values.append(json.loads(m[3]))
        except (ValueError, RecursionError):
            raise not_json(m, source) from None
    return values, payloads, joined


def _int64(seq: int | None) -> int:
    """A sequence number as the int64 column holds it: -1 for none; one past int64 by its low 62 bits (what
    TimeCheck uses of it is its value modulo 256)."""
    return -1 if seq is None else seq if -_INT64 <= seq < _INT64 else seq % (1 << 62)


def _seq_value(device: Any) -> int:
    """:func:`uwbcli.io.timecheck.epoch_seq` of an epoch whose device fields are ``device``, as an int64."""
    seq = device.get("seq") if isinstance(device, dict) else None
    return _int64(seq) if isinstance(seq, int) and not isinstance(seq, bool) else -1


class _Piece(NamedTuple):
    """Consecutive epochs as columns: ``matrix[i, j]`` is epoch i's range to ``keys[j]`` (NaN: none)."""

    t: np.ndarray
    tags: list[str]
    points: list[str | None]
    seq: np.ndarray
    keys: list[str]
    matrix: np.ndarray

    def rows(self, start: int, stop: int) -> _Piece:
        return _Piece(self.t[start:stop], self.tags[start:stop], self.points[start:stop], self.seq[start:stop],
                      self.keys, self.matrix[start:stop])


def _piece(t: Any, tags: list[str], points: list[str | None], seqs: Any, ranges: list[dict[str, float]]) -> _Piece:
    """A piece from per-epoch range dicts (its keys: every anchor of them, in first-seen order)."""
    import numpy as np

    keys = list(dict.fromkeys(chain.from_iterable(ranges)))
    matrix = np.empty((len(ranges), len(keys)))
    nan = math.nan
    for j, a in enumerate(keys):
        matrix[:, j] = [r.get(a, nan) for r in ranges]
    return _Piece(np.asarray(t, dtype=float), tags, points, np.asarray(seqs, dtype=np.int64), keys, matrix)


def _plain_piece(messages: list[Any], tags_ok: set[str], anchors_ok: dict[str, int]) -> _Piece | None:
    """The epochs of ``messages`` when every one is a plain good epoch (float t, a tag and anchors already
    checked, float ranges in bounds, optional fields of the right types), checked column-wise; else None and
    the caller checks them message by message."""
    import numpy as np

    if set(map(type, messages)) != {dict}:
        return None
    try:
        ts, tags, ranges = list(map(_T, messages)), list(map(_TAG, messages)), list(map(_RANGES, messages))
    except KeyError:
        return None
    if set(map(type, ts)) != {float} or set(map(type, tags)) != {str} or set(map(type, ranges)) != {dict}:
        return None
    if not tags_ok.issuperset(tags):  # tags_ok: strings that are tags as they stand (stripped, valid)
        return None
    shapes = set(map(tuple, ranges))  # each epoch's anchors in order (a tuple of a dict: its keys, 2x tuple(keys()))
    if not all(anchors_ok.keys() >= set(shape) for shape in shapes):
        return None
    values = list(chain.from_iterable(map(dict.values, ranges)))
    if values and set(map(type, values)) != {float}:
        return None
    t = np.array(ts, dtype=float)
    v = np.array(values, dtype=float)
    if not (np.all(np.abs(t) <= MAX_TIME_S) and np.all((v >= 0.0) & (v <= MAX_RANGE_M))):  # NaN fails too
        return None
    n = len(messages)
    if max(map(len, messages)) == 3:  # t, tag, ranges and nothing else
        points: list[str | None] = [None] * n
        seqs: Any = np.full(n, -1, dtype=np.int64)
    else:
        points = list(map(_POINT, messages))
        kinds = set(map(type, points))
        if kinds != {_NONE}:
            if not kinds <= {_NONE, str}:
                return None
            points = [p if p is None else p.strip() or None for p in points]
        devices = list(map(_DEVICE, messages))
        kinds = set(map(type, devices))
        if not set(map(type, map(_RAW, messages))) <= {_NONE, str} or not kinds <= {_NONE, dict}:
            return None
        seqs = np.full(n, -1, dtype=np.int64) if kinds == {_NONE} else list(map(_seq_value, devices))
    if len(shapes) == 1:  # every epoch ranged to the same anchors: the values are the matrix, row by row
        [shape] = shapes
        return _Piece(t, tags, points, np.asarray(seqs, dtype=np.int64), list(shape), v.reshape(n, len(shape)))
    return _piece(t, tags, points, seqs, ranges)


def _held_keys(messages: list[Any], piece: _Piece | None) -> int | None:
    """:func:`uwbcli.io.json_keys.held_keys` of a plain piece's messages when each has t, tag and ranges only
    (3 keys and its ranges: the piece's matrix holds each range once, NaN elsewhere); else None (not known)."""
    import numpy as np

    if piece is None or max(map(len, messages), default=0) != 3:
        return None
    return 3 * len(messages) + int(np.count_nonzero(~np.isnan(piece.matrix)))


class _Tables:
    """The epochs read and not yet handed out, as pieces; :meth:`take` makes the RangeTables."""

    SPLIT_BELOW = 16  # a batch that is not plain is halved (so that one odd epoch costs only its neighbours)

    def __init__(self, info: RangeLogInfoLike, chunk: int) -> None:
        self.info, self.chunk = info, chunk
        self.pieces: list[_Piece] = []
        self.pending = 0  # epochs in the pieces
        self.done = 0  # epochs handed out
        self.anchors: list[str] = []  # every anchor seen, in first-seen order ...
        self.first_at: list[int] = []  # ... and the number (0-based, in the log) of the epoch it first came in
        self.published = 0  # anchors added to info.anchors
        self.anchors_ok: dict[str, int] = {}
        self.tags_ok: set[str] = set()

    def _append(self, piece: _Piece) -> None:
        if len(piece.t):
            self.pieces.append(piece)
            self.pending += len(piece.t)

    def plain(self, messages: list[Any]) -> _Piece | None:
        """:func:`_plain_piece` of ``messages`` with the tags and anchors checked so far (nothing changed)."""
        return _plain_piece(messages, self.tags_ok, self.anchors_ok)

    def add(self, batch: list[RawMessage], messages: list[Any], source: str, piece: _Piece | None = None,
            tried: bool = False) -> None:
        """The epochs of ``messages``: ``piece`` (their :meth:`plain`, when ``tried``) if plain, else checked."""
        if not tried:
            piece = self.plain(messages)
        if piece is not None:
            self._append(piece)
        elif len(messages) < self.SPLIT_BELOW:
            self.add_checked(batch, messages, source)
        else:
            half = len(messages) // 2
            self.add(batch[:half], messages[:half], source)
            self.add(batch[half:], messages[half:], source)

    def add_checked(self, batch: list[RawMessage], messages: list[Any], source: str) -> None:
        """Message by message, with the per-epoch reader's checks; the epochs before a bad one are kept."""
        t: list[float] = []
        tags: list[str] = []
        ranges: list[dict[str, float]] = []
        points: list[str | None] = []
        seqs: list[int] = []
        try:
            for raw, msg in zip(batch, messages):
                where = lambda raw=raw: f"{source}: {describe_message(raw[0].topic, raw[1], raw[2])}"  # noqa: E731
                epoch = epoch_from_message(msg, where, RANGES_SCHEMA_NAME, raw[2])
                for a in epoch.ranges:
                    if a not in self.anchors_ok:
                        self.anchors_ok[a] = len(self.anchors)
                        self.anchors.append(a)
                        self.first_at.append(self.done + self.pending + len(t))
                if msg["tag"] == epoch.tag:
                    self.tags_ok.add(epoch.tag)
                t.append(epoch.t)
                tags.append(epoch.tag)
                ranges.append(epoch.ranges)
                points.append(epoch.point)
                seqs.append(_int64(epoch_seq(epoch)))
        finally:
            self._append(_piece(t, tags, points, seqs, ranges))

    def take(self, everything: bool = False) -> Iterator[RangeTable]:
        """Full tables of ``chunk`` epochs (and the rest too with ``everything``)."""
        import numpy as np

        while self.pending >= self.chunk or (everything and self.pending):
            n = min(self.chunk, self.pending)
            end = self.done + n
            anchors = self.anchors[:bisect_left(self.first_at, end)]
            self.info.anchors.extend(anchors[self.published:])  # what the per-epoch reader has added by then
            self.published = len(anchors)
            parts: list[_Piece] = []
            got = 0
            while got < n:
                piece = self.pieces[0]
                size = len(piece.t)
                if got + size > n:
                    parts.append(piece.rows(0, n - got))
                    self.pieces[0] = piece.rows(n - got, size)
                    got = n
                else:
                    parts.append(self.pieces.pop(0))
                    got += size
            column = {a: j for j, a in enumerate(anchors)}
            matrix = np.full((n, len(anchors)), np.nan)
            row = 0
            for part in parts:
                size = len(part.t)
                mine = [j for j, a in enumerate(part.keys) if a in column]  # not yet seen: no range in these rows
                if len(mine) == len(part.keys):
                    matrix[row:row + size, [column[a] for a in part.keys]] = part.matrix
                else:
                    matrix[row:row + size, [column[part.keys[j]] for j in mine]] = part.matrix[:, mine]
                row += size
            table = RangeTable(t=np.concatenate([p.t for p in parts]), tags=list(chain(*(p.tags for p in parts))),
                               anchors=list(anchors), ranges=matrix, points=list(chain(*(p.points for p in parts))),
                               seq=np.concatenate([p.seq for p in parts]))
            self.pending -= n
            self.done = end
            yield table


def iter_mcap_range_tables(stream: BinaryIO, source: str, info: RangeLogInfoLike, chunk: int = 4096
                           ) -> Iterator[RangeTable]:
    """The epochs of an MCAP range log (``/uwb/ranges``) as consecutive RangeTables of at most ``chunk`` epochs
    (``seq`` filled), exactly as ``RangeTable.from_epochs`` over ``iter_mcap_epochs`` gives them (see the
    module); nothing for a log without epochs."""
    if chunk < 1:
        raise ValueError(f"chunk must be at least 1, not {chunk}")
    info.format = "mcap"
    tables = _Tables(info, chunk)
    try:
        for batch in iter_mcap_payloads(stream, source, info.mcap, topics=(TOPIC_RANGES,)):
            messages, payloads, joined = _decoded(batch, source)
            piece = tables.plain(messages)
            repeat = first_duplicate(payloads, messages, joined, _held_keys(messages, piece))
            if repeat is not None:  # the epochs before it, then its error (as the per-epoch reader)
                if repeat[0]:
                    tables.add(batch[:repeat[0]], messages[:repeat[0]], source)
                raise duplicate_error(batch[repeat[0]], repeat[1], source)
            tables.add(batch, messages, source, piece, tried=True)
            yield from tables.take()
    except UwbError:
        yield from tables.take(everything=True)
        raise
    yield from tables.take(everything=True)
    info.mcap_done(source)
