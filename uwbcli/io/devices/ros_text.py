"""Text logs of a ROS driver of the EVK1000 / TREK1000: each report's fields as a Python list's repr,
``[u'mc', u'0f', u'000005a2', u'000004f3', u'00000612', u'0000054e', u'2a6b', u'3c', u'0024b5e1', u't0:0']``
(often after a prefix such as ``data:`` or a time stamp): the fields of the TREK1000 line (``trek1000.py``),
so each list is joined back into that line and parsed by :class:`~uwbcli.io.devices.trek1000.Trek1000Parser`
(same counters, same time base: the board's ms tick from ``start``)."""

from __future__ import annotations

import re
from collections.abc import Iterator

from uwbcli.io.devices.records import Record
from uwbcli.io.devices.trek1000 import Trek1000Parser

LIST = re.compile(r"\[\s*(u?['\"][^\]]*)\]")
ITEM = re.compile(r"u?'([^']*)'|u?\"([^\"]*)\"")


def list_to_line(text: str) -> str | None:
    """The TREK1000 line a ``[u'mc', ...]`` list holds, None if the text holds no such list."""
    m = LIST.search(text)
    if m is None:
        return None
    items = [a or b for a, b in ITEM.findall(m.group(1))]
    if not items or items[0] not in ("mc", "mr", "ma"):
        return None
    return " ".join(items)


class RosTextParser(Trek1000Parser):
    """``[u'mc', ...]`` lists -> the TREK1000 records of the lines they hold; other lines are unknown."""

    name = "ros"

    def parse_line(self, text: str, first: bool) -> Iterator[Record]:
        line = list_to_line(text)
        if line is None:
            yield self.unknown(text, first)
            return
        yield from super().parse_line(line, first)
