"""The one strict number parser every reader and option uses: a finite decimal, no underscores.

Python's ``float()`` accepts ``1_000``, ``nan``, ``inf`` and ``1e999`` (inf); a range log, a truth file or
an option value must not: :func:`parse_finite` rejects them with a readable :class:`ValueError`.
"""

from __future__ import annotations

import math

MAX_NUMBER_TEXT = 64  # characters: a longer "number" is not one (and int() of 4300+ digits raises)


def parse_finite(text: str, *, minimum: float | None = None, maximum: float | None = None) -> float:
    """``text`` as a finite float (optionally within ``[minimum, maximum]``), else ValueError saying why."""
    s = text.strip()
    if len(s) > MAX_NUMBER_TEXT:
        raise ValueError(f"{s[:20]!r}... ({len(s)} characters) is not a number")
    if "_" in s:
        raise ValueError(f"{s!r} is not a number (no underscores)")
    try:
        value = float(s)
    except ValueError:
        raise ValueError(f"{s!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{s!r} is not a finite number")
    if minimum is not None and value < minimum:
        raise ValueError(f"{s!r} is below {minimum:g}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{s!r} is above {maximum:g}")
    return value


def parse_integer(text: str) -> int:
    """``text`` as a plain decimal integer (an optional sign, digits; no underscores), else ValueError."""
    s = text.strip()
    body = s[1:] if s[:1] in "+-" else s
    if not body.isdigit() or not body.isascii() or len(body) > 18:
        raise ValueError(f"{s[:24]!r} is not an integer")
    return int(s)


def iso_seconds(text: str) -> float:
    """An ISO 8601 time (``Z`` or an offset; UTC when it names no zone) as Unix seconds; ValueError if it is not
    one."""
    import datetime as dt

    when = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.timezone.utc)
    return when.timestamp()
