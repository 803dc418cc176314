"""The localize stage without click: range epochs in, one track row per epoch out.

- :mod:`.ranges`: ranges in the site's order, Eq. 5 calibration, the horizontal reduction (tag height);
- :mod:`.methods`: a method's class, its track columns, the smoothing rule;
- :mod:`.batch`: whole logs (or chunks) through each tag's vectorised ``run``, rows back in input order
  (:func:`run_method` is what ``uwb bench`` times);
- :mod:`.run`: the entry point :class:`LocalizeRun` (chunked, live and offline runs, and their
  :class:`LocalizeSummary`); :mod:`.localizer`: the streaming :class:`Localizer`;
- :mod:`.swapcheck`: the swap test (two anchors' ids exchanged) a run and a bench make before a fix is ``ok``;
  :mod:`.sitefit`: the fits it and the doctor share (residuals, the common bias, a bias per anchor).
"""

from uwbcli.localize.batch import localize_table, run_method, run_per_tag
from uwbcli.localize.methods import (
                                     BASE_COLUMNS,
                                     MethodInfo,
                                     SmoothNeedsFilterError,
                                     can_smooth,
                                     check_smooth,
                                     estimator_columns,
                                     method_catalogue,
                                     method_class,
                                     track_columns,
)
from uwbcli.localize.ranges import PreparedRanges, RangePreparer, prepare_ranges
from uwbcli.localize.run import (
                                     Localizer,
                                     LocalizeRun,
                                     LocalizeSummary,
                                     Mode,
                                     localize_as_available,
                                     localize_chunks,
                                     localize_epochs,
)

__all__ = ["BASE_COLUMNS", "LocalizeRun", "LocalizeSummary", "Localizer", "MethodInfo", "Mode", "PreparedRanges",
           "RangePreparer", "SmoothNeedsFilterError", "can_smooth", "check_smooth", "estimator_columns",
           "localize_as_available", "localize_chunks", "localize_epochs", "localize_table", "method_catalogue",
           "method_class", "prepare_ranges", "run_method", "run_per_tag", "track_columns"]
