"""A range log between CSV and MCAP, whole: the work unit of ``uwb convert`` (one file, or each of several in
``uwbcli.parallel``'s workers). The streaming MCAP writer of a live pipe is ``uwb convert``'s own."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from uwbcli.io.mcap_write_fast import Compression


@dataclass
class Converted:
    """What one conversion did (picklable: it comes back from a worker)."""

    epochs: int
    in_format: str
    truncated: bool  # a cut-short MCAP input: every complete chunk was kept
    warnings: list[str] = field(default_factory=list)  # damaged chunks skipped (the later ones were read)


def convert_file(log_path: str, output: str, out_format: str, site_anchors: Sequence[str] | None = None,
                 compression: Compression = "zstd") -> Converted:
    """``log_path`` (MCAP or CSV) to ``output`` as ``out_format`` ("csv": anchor columns in the site's order
    with ``site_anchors``, else the input's; "mcap": chunks ``compression``'s); no epochs is an error and
    writes nothing."""
    from uwbcli.io.rangelog import RangeLogInfo, read_range_log, require_epochs
    from uwbcli.io.rangelog_write import csv_anchor_columns, write_range_log

    info = RangeLogInfo(log_path)
    epochs = list(require_epochs(read_range_log(log_path, info), info))
    columns = csv_anchor_columns(epochs, site_anchors, info.anchors) if out_format == "csv" else None
    count = write_range_log(epochs, output, "mcap" if out_format == "mcap" else "csv", columns, compression)
    warnings = info.damage_warnings()
    extra = [a for a in columns or () if site_anchors is not None and a not in site_anchors]
    if extra:  # kept (nothing the log holds is dropped), but a typo'd site or another site's log says so here
        warnings.append(f"{info.source}: {'anchors' if len(extra) > 1 else 'anchor'} {', '.join(extra)} ranged "
                        "but not in the site: kept, after the site's columns")
    return Converted(count, info.format, bool(info.mcap.truncated), warnings)
