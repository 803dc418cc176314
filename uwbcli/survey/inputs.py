"""What `uwb survey` reads: the anchor-anchor ranges and walks of its logs, the anchors held fixed, heights."""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field

from uwbcli.errors import UwbError
from uwbcli.io.anchor_ranges import AnchorRangeLog, read_anchor_ranges
from uwbcli.io.rangelog import load_range_table
from uwbcli.model import RangeTable
from uwbcli.model.numbers import parse_finite


def parse_assignment(text: str, option: str, dims: tuple[int, ...]) -> tuple[str, tuple[float, ...]]:
    """``A0=0,0,2.1`` -> ("A0", (0.0, 0.0, 2.1)); the count of numbers must be one of ``dims``."""
    name, sep, values = text.partition("=")
    name = name.strip()
    try:
        nums = tuple(parse_finite(v, minimum=-1e6, maximum=1e6) for v in values.split(","))
    except ValueError:
        nums = ()
    if not sep or not name or len(nums) not in dims:
        want = " or ".join(str(d) for d in dims)
        raise UwbError(f"{text!r} is not ID={want} comma-separated numbers", field=option)
    return name, nums


def natural_key(name: str) -> tuple:
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


@dataclass
class SurveyInputs:
    anchor_ranges: AnchorRangeLog
    walk: RangeTable
    anchor_ids: list[str]  # every anchor named by the logs (and --fix, the site), in survey order
    sources: list[str] = field(default_factory=list)  # the logs, as messages name them


def read_inputs(paths: Iterable[str], fixed: Iterable[str], site_anchors: Iterable[str] = ()) -> SurveyInputs:
    """Read every log (twice: :func:`~uwbcli.io.streams.reread_path`; a log named twice is an error: its data
    would count twice); the anchor order is the site's, then natural order (A0, A1, ..., A10)."""
    import os

    from uwbcli.io.many import expand_inputs
    from uwbcli.io.streams import display_name, reread_path

    paths = expand_inputs(list(paths))  # a log named twice (also as a link, ./x): refused, as localize and info do
    first_pass = []
    for p in paths:  # (a missing file: the reader's error)
        again = reread_path(p)
        if again is None and (p == "-" or os.path.exists(p)):
            raise UwbError("a log is read twice (its anchor-anchor ranges, then its walk): give a file, not a pipe, "
                           "a FIFO or a terminal", source="<stdin>" if p == "-" else p)
        first_pass.append(again or p)
    aa = read_anchor_ranges(first_pass)
    walk = load_range_table(paths)
    seen = set(aa.anchors()) | {a for k, a in enumerate(walk.anchors) if len(walk) and
                                 (walk.ranges[:, k] == walk.ranges[:, k]).any()}
    fixed = list(fixed)
    unknown = [a for a in fixed if a not in seen]
    if unknown:
        raise UwbError(f"--fix names anchor(s) {', '.join(unknown)} that no log ranges to "
                       f"(anchors in the logs: {', '.join(sorted(seen, key=natural_key)) or 'none'})", field="--fix")
    order = [a for a in site_anchors if a in seen] + sorted(seen - set(site_anchors), key=natural_key)
    if not aa.ranges and not len(walk):
        raise UwbError("the log(s) hold neither anchor-anchor ranges (ma reports, /uwb/anchor_ranges) nor a walk "
                       "(tag ranges): nothing to survey from", source=", ".join(paths))
    return SurveyInputs(aa, walk, order, [display_name(p) for p in paths])
