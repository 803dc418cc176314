"""Duplicate keys in JSON messages (an MCAP range log's ``/uwb/ranges`` epochs, its track rows).

JSON allows an object to name a key twice and every decoder keeps the last value: an epoch
``{"ranges": {"A0": 7.132, "A0": 7.504}}`` would silently become a range to A0 of 7.504 (and A1's range, if
that was the second key, lost). A site or calibration file refuses them (:mod:`uwbcli.io.jsonfile`); a message
is refused too, by the readers, with this module, at the cost of a count. Every key of a JSON text is followed
by its colon, and a colon is otherwise only inside a string: a text's colons (:func:`colons`, one byte counted:
a batch's in one call) are at least the keys it names, repeats included, and those at least the keys its decoded
value holds (:func:`held_keys`, objects two deep: deeper ones are not counted), so when the colons are as many
as the held keys no key is named twice. Else (a colon in a string, an object three deep) a second count: in a
text with no white space after a quote (:func:`plain_text`: what uwb, devices and json.dumps write) every key
ends ``":`` (a key's closing quote is never escaped) and an escape can only add a ``":`` (``\\":`` inside a
string), never hide one: the keys it names (:func:`named_keys`) are the keys it holds when no key is named
twice. When the counts disagree, or the text is not plain, :func:`duplicate_key` decodes it again keeping every
pair and says which key it is, if one is.
"""

from __future__ import annotations

import json
from itertools import chain
from typing import Any

_NOT_PLAIN = (b'" ', b'"\t', b'"\n', b'"\r')  # white space between a key and its colon


def plain_text(text: bytes) -> bool:
    """Whether ``text`` has no white space after a quote: each of its keys is counted (a string's escaped
    ``\\":`` adds a mention, which only sends the text to :func:`duplicate_key`)."""
    return not any(odd in text for odd in _NOT_PLAIN)


def colons(text: bytes) -> int:
    """The colons of a JSON text: its keys, repeats included, and the colons inside its strings."""
    return text.count(b":")


def named_keys(text: bytes) -> int:
    """The keys a plain JSON text (:func:`plain_text`) names, repeats included (each ends ``":``)."""
    return text.count(b'":')


def held_keys(values: list[Any]) -> int:
    """The keys the decoded ``values`` hold: their objects' and those objects' objects' (not deeper)."""
    objects = [v for v in values if type(v) is dict]
    inner = [x for x in chain.from_iterable(map(dict.values, objects)) if type(x) is dict]
    return sum(map(len, objects)) + sum(map(len, inner))


class _Pairs(list[Any]):  # an object's (key, value) pairs, in order, repeats kept
    pass


def _first_repeat(value: Any, path: str) -> str | None:
    if isinstance(value, _Pairs):
        seen: set[str] = set()
        for key, item in value:
            if key in seen:
                return path + key
            seen.add(key)
            found = _first_repeat(item, f"{path}{key}.")
            if found is not None:
                return found
    elif isinstance(value, list):
        for item in value:
            found = _first_repeat(item, path)
            if found is not None:
                return found
    return None


def duplicate_key(payload: bytes) -> str | None:
    """The first key that a JSON text names twice in one object, as a dotted path (``ranges.A0``, ``t``), or None
    (no repeat, or not JSON: the decoder's own error says that)."""
    try:
        value = json.loads(payload, object_pairs_hook=_Pairs)
    except (ValueError, RecursionError):
        return None
    return _first_repeat(value, "")


def first_duplicate(payloads: list[bytes], values: list[Any], joined: bytes | None = None,
                    held: int | None = None) -> tuple[int, str] | None:
    """The index of the first payload (``values``: their decoded values) that names a key twice in one object,
    and that key (:func:`duplicate_key`), or None: one count of the batch (its :func:`colons`, then its
    :func:`named_keys`); a payload decoded again only when the counts of its batch and then its own disagree.
    ``joined``: the payloads joined (by nothing or commas: neither adds a colon or a quote), ``held``:
    :func:`held_keys` of ``values``, when the caller has them."""
    joined = b"".join(payloads) if joined is None else joined
    held = held_keys(values) if held is None else held
    if colons(joined) == held or plain_text(joined) and named_keys(joined) == held:
        return None
    for i, (payload, value) in enumerate(zip(payloads, values)):
        if repeats_a_key(payload, value) and (key := duplicate_key(payload)) is not None:
            return i, key
    return None


def repeats_a_key(payload: bytes, value: Any) -> bool:
    """Whether ``payload`` (decoded: ``value``) may name a key twice: :func:`duplicate_key` then says."""
    held = held_keys([value])
    return colons(payload) != held and (not plain_text(payload) or named_keys(payload) != held)


def duplicate_message(key: str) -> str:
    """What an error says of a repeated key: an epoch's anchor (``ranges.A0``) by its id, any other by its path."""
    anchor = key.removeprefix("ranges.")
    if anchor != key and "." not in anchor:
        return f"anchor {anchor!r} appears twice"
    return f"field {key!r} appears twice"
