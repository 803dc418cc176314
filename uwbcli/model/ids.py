"""The character set of tag, anchor and reference-point ids, checked in one place by every reader.

An id is 1 to 32 characters of ``A-Z a-z 0-9 _ . -`` (docs/formats.md, "Ids"). Ids are echoed in messages
(a newline in one would forge ``uwb: error:`` lines) and become MCAP topics (``/uwb/pose/<tag>``: a ``/`` or
``..`` would escape the namespace), so nothing else is accepted. ``t``, ``tag``, ``point`` and ``raw`` are
the range log's own columns and cannot name an anchor.
"""

from __future__ import annotations

import re

from uwbcli.errors import UwbError

ID_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,32}")
ID_RULE = "1 to 32 characters of A-Z a-z 0-9 _ . -"
RESERVED_ANCHOR_IDS = ("t", "tag", "point", "raw")


def id_problem(value: object, kind: str = "id") -> str | None:
    """Why ``value`` is not a valid id of ``kind`` (``tag``, ``anchor``, ``point``), or None when it is.
    The message shows the value escaped (``ascii``), never raw."""
    if not isinstance(value, str):
        return f"{kind} id {value!r} is not a string"
    if not ID_PATTERN.fullmatch(value) or value in (".", ".."):
        shown = ascii(value if len(value) <= 40 else value[:40] + "...")
        return f"{kind} id {shown} is not valid ({ID_RULE})"
    if kind == "anchor" and value in RESERVED_ANCHOR_IDS:
        return f"anchor id {value!r} is reserved (a range log column)"
    return None


def check_id(value: object, kind: str = "id", *, source: str | None = None, line: int | None = None,
             field: str | None = None) -> str:
    """``value`` when it is a valid id (see :func:`id_problem`), else a :class:`UwbError` located at
    ``source``, ``line``, ``field``."""
    problem = id_problem(value, kind)
    if problem is not None or not isinstance(value, str):
        raise UwbError(problem or "not a string", source=source, line=line, field=field)
    return value


def listed(ids: list[str], most: int) -> str:
    """Ids as a message lists them: ``A0, A1, A2``, at most ``most``, then how many more."""
    shown = ", ".join(ids[:most])
    return shown if len(ids) <= most else f"{shown} and {len(ids) - most} more"
