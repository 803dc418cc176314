"""MCAP with JSON messages: one writer and one reader that every MCAP format of uwb goes through.

The writer registers each topic with its JSON schema on first use, names the library ``uwbcli <version>``,
writes the ``uwb`` metadata record (:mod:`uwbcli.io.provenance`) first, works on pipes (see
:class:`uwbcli.io.streams.TellingWriter`) and can ``flush()`` a chunk so a live reader downstream sees it and a
crash loses at most what came after. The reader (:mod:`uwbcli.io.mcap_read`) never seeks: it reads files and
pipes alike, yields messages in stream order, a file cut short (no summary, a partial record) still yields every
complete chunk, telling the caller it was truncated, and a damaged chunk is skipped and reported while the
chunks after it are read.
"""

from __future__ import annotations

import functools
import io
import json
import math
import time
from collections.abc import Callable
from typing import Any, BinaryIO

from uwbcli import __version__
from uwbcli.errors import UwbError
from uwbcli.io.mcap_read import (  # noqa: F401  (the reader's names, imported from here by callers)
    MAX_CHUNK_BYTES,
    MAX_CHUNK_RATIO,
    McapDamage,
    McapMessage,
    McapReadState,
    TopicInfo,
    iter_mcap_messages,
)
from uwbcli.io.mcap_write_fast import (
    Compression,
    _chunk_finisher,
    _message_adder,
    _records_adder,
    add_one_by_one,
    compressor,
    first_places,
    first_seen,
    record_ends,
)
from uwbcli.io.provenance import METADATA_NAME, run_metadata
from uwbcli.io.schemas import SCHEMAS

LIBRARY = f"uwbcli {__version__}"
MAX_LOG_TIME_NS = (1 << 64) - 1  # MCAP log times are unsigned 64-bit nanoseconds: 1970 .. 2554


def log_time_ns(t_seconds: float) -> int:
    """Seconds to an MCAP log time (negative clamps to 0), or a UwbError for a time MCAP cannot hold."""
    if not math.isfinite(t_seconds):
        raise UwbError(f"time {t_seconds!r} s is not finite: MCAP cannot hold it as a log time")
    ns = max(0, int(round(t_seconds * 1e9)))
    if ns > MAX_LOG_TIME_NS:
        raise UwbError(f"time {t_seconds!r} s is past what an MCAP log time can hold (2^64 ns, the year 2554)")
    return ns


_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False)  # one encoder: json.dumps with options builds
# a new one per call


def _json_bytes(obj: Any) -> bytes:
    return _ENCODER.encode(obj).encode()


json_bytes = _json_bytes  # the bytes every uwb MCAP message is (compact separators, no NaN)
json_string = json.encoder.encode_basestring_ascii  # a str's JSON text, as encoded


def json_number_bytes(values: Any) -> list[bytes]:
    """The JSON texts (ASCII bytes: what the bulk MCAP writers join) the encoder writes for ``values`` (a float
    array) taken as floats: ``repr`` of each, and ``null`` for NaN and inf (a message has them as None). With
    orjson (the ``json`` extra) the digits come from its shortest round-trip formatter (15x faster than
    ``repr``; :func:`_array_dumps` says when)."""
    import numpy as np

    values = np.asarray(values, dtype=float)
    dumps = _array_dumps()
    if dumps is not None and values.ndim == 1 and len(values):
        texts = dumps(np.ascontiguousarray(values))[1:-1].split(b",")
        for i in _exponent_form(values).tolist():  # repr's exponent form: its own text
            texts[i] = float.__repr__(float(values[i])).encode("ascii")
        return texts
    texts = [text.encode("ascii") for text in map(float.__repr__, values.tolist())]
    for i in np.flatnonzero(~np.isfinite(values)).tolist():
        texts[i] = b"null"
    return texts


def json_int_bytes(values: Any) -> list[bytes]:
    """The JSON texts of an int64 array's values, as ASCII bytes."""
    import numpy as np

    values = np.ascontiguousarray(values, dtype=np.int64)
    dumps = _array_dumps()
    if dumps is not None and values.ndim == 1 and len(values):
        return dumps(values)[1:-1].split(b",")
    return [b"%d" % v for v in values.tolist()]


def _exponent_form(values: Any) -> Any:
    """Where ``repr`` writes a float of ``values`` with an exponent (orjson writes those otherwise)."""
    import numpy as np

    magnitude = np.abs(values)  # NaN: in neither test (null)
    low, high = _POSITIONAL
    return np.flatnonzero(((magnitude < low) & (magnitude != 0)) | ((magnitude >= high) & (magnitude < math.inf)))


_POSITIONAL = (1e-4, 1e16)  # repr writes a finite float of magnitude in [1e-4, 1e16) (or 0) without an exponent


@functools.cache
def _array_dumps() -> Callable[[Any], bytes] | None:
    """orjson's ``dumps`` of a 1-D float64 array (``[a,b,...]``, NaN and inf as ``null``), or None without
    orjson or when its texts are not ``repr``'s. Both write the shortest digits that read back as the same
    float, nearest the value when several are as short; for magnitudes in [1e-4, 1e16) and 0 both write them
    positionally (one ``.0`` at least), which a probe checks here (tests/io/test_json_numbers.py checks
    millions); outside that :func:`json_number_bytes` uses ``repr``."""
    try:
        import orjson
    except ImportError:
        return None
    import numpy as np

    option = orjson.OPT_SERIALIZE_NUMPY

    def dumps(values: Any) -> bytes:
        return orjson.dumps(values, option=option)

    k = np.arange(256.0)  # and 256 values of 16-17 digits over the magnitudes (no numpy.random: 10 ms to load)
    probe = np.concatenate([[0.0, -0.0, 1.0, 0.1, 1 / 3, 2 / 3, 1e-4, 1.0000000000000002e-4, 9999999999999998.0,
                             2.0 ** 53, 2.0 ** 53 + 2, 123456.789, 5e-4, 1e15, 0.3, 2.675, 1765584000.099736],
                            (np.sin(k * 0.7390851332151607) + 1.0 / (k + 3)) * 10.0 ** (k % 20 - 4)])
    magnitude = np.abs(probe)
    probe = probe[(magnitude == 0) | ((magnitude >= _POSITIONAL[0]) & (magnitude < _POSITIONAL[1]))]
    try:
        same = dumps(probe)[1:-1].decode("ascii").split(",") == list(map(float.__repr__, probe.tolist()))
    except (TypeError, ValueError):  # an orjson without numpy support
        return None
    return dumps if same else None


class McapJsonWriter:
    """Write JSON messages to MCAP topics; each topic's schema comes from :data:`SCHEMAS`."""

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 256 * 1024, compression: Compression = "zstd",
                 fast: bool = True) -> None:
        """``compression``: each chunk's (:data:`uwbcli.io.mcap_write_fast.COMPRESSIONS`); ``fast``: the fast paths of
        :mod:`uwbcli.io.mcap_write_fast` (the same records, zstd at its level), else mcap's own methods."""
        from mcap.writer import CompressionType, Writer

        compressor(compression)  # ValueError for a name that is not one of COMPRESSIONS
        if isinstance(stream, io.RawIOBase):  # a pipe's TellingWriter: mcap would buffer it in a BufferedWriter of
            stream = io.BufferedWriter(stream)  # its own and never flush that at finish (the summary and footer lost)
        self._stream = stream
        self._writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType[compression.upper()])
        self._writer.start(profile="", library=LIBRARY)
        finisher = _chunk_finisher(self._writer, compression) if fast else None
        if finisher is not None:
            self._writer._Writer__finalize_chunk = finisher  # type: ignore[attr-defined]  # flush, finish and a full chunk call it
        self._add_message = _message_adder(self._writer) if fast else self._writer.add_message
        self._add_records = _records_adder(self._writer) if fast else None
        self.metadata(METADATA_NAME, run_metadata())  # first, so a file cut short still says what made it
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._finished = False

    def channel(self, topic: str, schema_name: str) -> int:
        channel_id = self._channel_ids.get(topic)
        if channel_id is None:
            schema_id = self._schema_ids.get(schema_name)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=schema_name, encoding="jsonschema", data=_json_bytes(SCHEMAS[schema_name])
                )
                self._schema_ids[schema_name] = schema_id
            channel_id = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)
            self._channel_ids[topic] = channel_id
            self._sequence[topic] = 0
        return channel_id

    def write(self, topic: str, schema_name: str, message: dict[str, Any], log_time_ns: int | None = None,
              publish_time_ns: int | None = None) -> None:
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        publish_time_ns = log_time_ns if publish_time_ns is None else publish_time_ns
        for ns in (log_time_ns, publish_time_ns):
            if not 0 <= ns <= MAX_LOG_TIME_NS:
                raise UwbError(f"log time {ns} ns on {topic} is outside what MCAP can hold (0 .. 2^64-1 ns)")
        try:
            data = _json_bytes(message)
        except (ValueError, TypeError) as err:  # NaN, inf, or a value JSON has no form for
            raise UwbError(f"message {self._sequence.get(topic, 0) + 1} on {topic} cannot be written as JSON: "
                           f"{err}") from None
        channel_id = self.channel(topic, schema_name)
        self._add_message(channel_id, log_time_ns, data, publish_time_ns, self._sequence[topic])
        self._sequence[topic] += 1

    def write_body(self, topics: list[tuple[str, str]], which: Any, log_times: Any, lengths: Any, body: Any) -> None:
        """Messages already JSON, in a few numpy calls per chunk: message k on ``topics[which[k]]`` (a (topic,
        schema name) pair) at ``log_times[k]`` (publish time the same), its data the ``lengths[k]`` bytes of
        ``body`` (a writable uint8 array) after :data:`RECORD_HEAD` bytes left for its record head; the bytes
        :meth:`write` of each gives."""
        import numpy as np

        n = len(which)
        if n == 0:
            return
        for ns in (int(log_times.min()), int(log_times.max())):
            if not 0 <= ns <= MAX_LOG_TIME_NS:
                raise UwbError(f"log time {ns} ns is outside what MCAP can hold (0 .. 2^64-1 ns)")
        distinct, places = (a.tolist() for a in first_places(which))
        cuts = {0, n}  # each new topic's first message: a channel registered there starts a run
        for w, place in zip(distinct, places):
            if topics[w][0] not in self._channel_ids:
                cuts.add(place)
        ids = np.zeros(max(distinct) + 1, np.int64)
        ends = record_ends(lengths)
        bounds = sorted(cuts)
        for start, stop in zip(bounds, bounds[1:]):
            part = which[start:stop]
            present = first_seen(part).tolist()
            for w in present:
                if ids[w] == 0:
                    ids[w] = self.channel(*topics[w])
            channels = ids[part]
            sequences = np.empty(stop - start, np.int64)
            for w in present:  # each topic's messages numbered on from its last
                mine = part == w
                topic = topics[w][0]
                first = self._sequence[topic]
                count = int(np.count_nonzero(mine))
                sequences[mine] = np.arange(first, first + count)
                self._sequence[topic] = first + count
            run_ends = ends[start:stop + 1] - ends[start] if start else ends[:stop + 1]
            self._add_run(channels, log_times[start:stop], sequences, lengths[start:stop], run_ends,
                          body[ends[start]:ends[stop]])

    def _add_run(self, channels: Any, log_times: Any, sequences: Any, lengths: Any, ends: Any, body: Any) -> None:
        if self._add_records is None:
            add_one_by_one(self._add_message, channels, log_times, sequences, ends, body)
        else:
            self._add_records(channels, log_times, sequences, lengths, ends, body)

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        """A metadata record; values are stringified (MCAP metadata is string to string)."""
        self._writer.add_metadata(name, {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})

    def flush(self) -> None:
        """End the current chunk and push it to the stream (mcap >= 1.6)."""
        self._writer.flush()

    def finish(self) -> None:
        if not self._finished:
            self._finished = True
            self._writer.finish()
            self._stream.flush()
