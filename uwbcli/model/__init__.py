"""The data every stage shares, plain containers with no I/O: a site, ranging epochs and whole range logs,
calibration tables (Eq. 2 and 5) and tracks. ``uwbcli.io`` reads and writes them; ``uwbcli.algorithms`` sees
only arrays (anchor coordinates, ranges with NaN for "no range").
"""

from typing import TYPE_CHECKING, Any

from uwbcli.model.ids import ID_PATTERN, ID_RULE, RESERVED_ANCHOR_IDS, check_id, id_problem
from uwbcli.model.ranges import Epoch, RangeTable, horizontal_ranges, tag_rows
from uwbcli.model.site import Site
from uwbcli.model.track import TEXT_COLUMNS, Track

if TYPE_CHECKING:
    from uwbcli.model.calibration import (
                                          FORMAT,
                                          MODEL_TEXT,
                                          CalibrationApplier,
                                          CalibrationTable,
                                          ChannelCalibration,
                                          ErrorStats,
    )

# Imported on first use (PEP 562): a run without a calibration table does not create its three dataclasses
_CALIBRATION = ("FORMAT", "MODEL_TEXT", "CalibrationApplier", "CalibrationTable", "ChannelCalibration", "ErrorStats")


def __getattr__(name: str) -> Any:
    if name in _CALIBRATION:
        import uwbcli.model.calibration as calibration

        return getattr(calibration, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = ["ID_PATTERN", "ID_RULE", "RESERVED_ANCHOR_IDS", "check_id", "id_problem",
           "FORMAT", "MODEL_TEXT", "TEXT_COLUMNS", "CalibrationApplier", "CalibrationTable", "ChannelCalibration",
           "Epoch", "ErrorStats", "RangeTable", "Site", "Track", "horizontal_ranges", "tag_rows"]
