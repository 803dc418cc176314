"""An MCAP range log whose epoch names an anchor twice (JSON allows it, every decoder keeps the last value): an
error naming the message and the anchor, by both readers, after the epochs before it (before: A1's range put on
A0, A1 empty, exit 0)."""

from __future__ import annotations

import io

import pytest

from tests.conftest import SAMPLES, run_uwb
from uwbcli.errors import UwbError
from uwbcli.io.json_keys import duplicate_key, first_duplicate
from uwbcli.io.rangelog import read_range_chunks, read_range_log

WALK = SAMPLES / "sim" / "walk.mcap"
ERROR = "message 11 on /uwb/ranges (log time 1765584001.000056982 s): anchor 'A0' appears twice"


def _rewritten(tmp_path, change) -> str:
    """samples/sim/walk.mcap written again (the mcap library's writer) with ``change(i, payload)`` of each
    message."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(WALK, "rb") as f:
        messages = list(make_reader(f).iter_messages())
    buf = io.BytesIO()
    w = Writer(buf)
    w.start(profile="", library="uwbcli test")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    for i, (schema, channel, m) in enumerate(messages):
        if schema.id not in schemas:
            schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
        if channel.id not in channels:
            channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding, schemas[schema.id])
        w.add_message(channels[channel.id], m.log_time, change(i, m.data), m.publish_time)
    w.finish()
    path = tmp_path / "dup.mcap"
    path.write_bytes(buf.getvalue())
    return str(path)


def _a1_as_a0(i: int, data: bytes) -> bytes:
    return data.replace(b'"A1":', b'"A0":') if i == 10 else data


def test_an_anchor_twice_in_an_epoch_is_an_error_after_the_epochs_before(tmp_path) -> None:
    path = _rewritten(tmp_path, _a1_as_a0)
    got = []
    with pytest.raises(UwbError) as err:
        got.extend(read_range_log(path))
    assert str(err.value) == f"{path}: {ERROR}" and len(got) == 10
    tables = []
    with pytest.raises(UwbError) as err:
        tables.extend(read_range_chunks(path, chunk=4))
    assert str(err.value) == f"{path}: {ERROR}" and sum(len(t) for t in tables) == 10


def test_convert_refuses_it_in_one_line(tmp_path) -> None:
    path = _rewritten(tmp_path, _a1_as_a0)
    out = run_uwb("convert", path, "-o", tmp_path / "o.csv")
    assert out.returncode == 1
    assert out.stderr.decode().splitlines() == [f"uwb: error: {path}: {ERROR}"]


def test_no_false_alarm_on_keys_in_strings_or_deeper(tmp_path) -> None:
    """A ``":`` inside a string (escaped), a key-like text in the raw device line and a device object two deep
    are no repeat: the log reads whole, as the sample does."""
    def change(i: int, data: bytes) -> bytes:
        if i != 10:
            return data
        return data[:-1] + b',"raw":"\\"A0\\": \\"A0\\":","device":{"dev":{"a":1,"a2":{"b":2}},"seq":5}}'

    path = _rewritten(tmp_path, change)
    assert len(list(read_range_log(path))) == len(list(read_range_log(str(WALK))))
    assert sum(len(t) for t in read_range_chunks(path, chunk=8)) == len(list(read_range_log(str(WALK))))


def test_duplicate_key_names_the_path() -> None:
    assert duplicate_key(b'{"t":1,"ranges":{"A0":1,"A1":2,"A0":3}}') == "ranges.A0"
    assert duplicate_key(b'{"t":1,"t":2}') == "t"
    assert duplicate_key(b'{"a":[{"b":1},{"b":2,"b":3}]}') == "a.b"
    assert duplicate_key(b'{"t":1,"x":"\\"t\\":"}') is None
    assert duplicate_key(b"{not json") is None
    payloads = [b'{"t":1,"ranges":{"A0":1}}', b'{"t" :2,"ranges":{"A0":1}}', b'{"t":3,"ranges":{"A0":1,"A0":2}}']
    import json

    values = [json.loads(p) for p in payloads]
    assert first_duplicate(payloads, values) == (2, "ranges.A0")
    assert first_duplicate(payloads[:2], values[:2]) is None


def test_escapes_keep_the_count_exact() -> None:
    """A device line kept with escapes (a TREK1000 TSV's ``\\t``, as `uwb record` stores it) is still counted: a
    key's closing quote is never escaped, so an escape only adds mentions (review: every such message was decoded
    a second time); a repeat behind an escaped key is still found."""
    import json

    from uwbcli.io.json_keys import named_keys, plain_text

    tsv = b'{"t":1,"ranges":{"A0":1.5},"raw":"mc\\t01\\t000005d2"}'
    assert plain_text(tsv) and named_keys(tsv) == 4
    assert first_duplicate([tsv], [json.loads(tsv)]) is None
    escaped_key = b'{"t":1,"ranges":{"A0":1,"\\u00410":2}}'  # "\u00410" is "A0" again
    assert first_duplicate([escaped_key], [json.loads(escaped_key)]) == (0, "ranges.A0")


def test_the_colon_count_and_its_second_count() -> None:
    """A batch whose colons are as many as its held keys has no repeat (each key has its colon); a colon in a
    string sends it to the second count, which still finds a repeat behind it and passes a text without one."""
    import json

    from uwbcli.io.json_keys import colons, held_keys

    plain = [b'{"t":1.5,"tag":"T0","ranges":{"A0":1.5,"A1":2.5}}', b'{"t":2.5,"tag":"T0","ranges":{}}']
    values = [json.loads(p) for p in plain]
    assert colons(b",".join(plain)) == held_keys(values) == 8 and first_duplicate(plain, values) is None
    in_string = [b'{"t":1,"raw":"mr 0f: 05","ranges":{"A0":1}}']
    assert first_duplicate(in_string, [json.loads(in_string[0])]) is None
    repeat = [in_string[0], b'{"t":1,"raw":"a:b","ranges":{"A0":1,"A0":2}}']
    assert first_duplicate(repeat, [json.loads(p) for p in repeat]) == (1, "ranges.A0")
    deep = [b'{"t":1,"device":{"dev":{"a":1,"a":2}}}']  # three deep: not held, so counted apart
    assert first_duplicate(deep, [json.loads(deep[0])]) == (0, "device.dev.a")
