"""The calibrate stage: each channel's scale-factor error and bias (paper Eq. 3-5), as a calibration table.

Two ways: at surveyed reference points (:mod:`.points`, the paper's, with the Eq. 3-4 fit in :mod:`.fit`), or
from an ordinary walk (:mod:`.walk`, selfcal; reference-point sessions may join it). The table types are
:mod:`uwbcli.model.calibration`; reading and writing them :mod:`uwbcli.io.calibration_file`.
"""

from uwbcli.calibrate.fit import ChannelFit, GroupedFit, distinct_counts, fit_channel, fit_grouped
from uwbcli.calibrate.points import (
                                     PointCalibration,
                                     calibrate_at_points,
                                     fit_calibration,
                                     labelled_epochs,
                                     reference_distances,
)
from uwbcli.calibrate.walk import (
                                     WALK_METHOD,
                                     calibration_from_walk,
                                     join_walk,
                                     point_epoch_warnings,
                                     result_to_calibration,
                                     result_to_channels,
)

__all__ = ["ChannelFit", "GroupedFit", "distinct_counts", "fit_channel", "fit_grouped",
           "PointCalibration", "calibrate_at_points", "fit_calibration", "labelled_epochs", "reference_distances",
           "WALK_METHOD", "calibration_from_walk", "join_walk", "point_epoch_warnings", "result_to_calibration",
           "result_to_channels"]
