"""selfcal: the batch self-calibration of a walk (whole track + every channel's bias and scale-factor error).

:func:`self_calibrate` (options: :class:`SelfCalOptions`) gives a :class:`SelfCalResult`; :class:`SelfCal` is
the method registry's face of it. The modules: :mod:`.problem` (the sparse least-squares problem and the
start), :mod:`.solver` (Levenberg-Marquardt, scipy, IRLS), :mod:`.covariance` (covariance, noise, noise
propagation), :mod:`.passes` (the steps), :mod:`.result` (the verdict), :mod:`.estimator`. See docs/selfcal.md.
"""

from uwbcli.algorithms.selfcal.estimator import SelfCal, self_calibrate
from uwbcli.algorithms.selfcal.options import (
                                               BIAS_CORRECTIONS,
                                               CHANNEL_FIT_ACCEL_PSD,
                                               KNOWN_SIGMA_M,
                                               SOLVERS,
                                               BiasCorrection,
                                               SelfCalOptions,
                                               Solver,
)
from uwbcli.algorithms.selfcal.problem import correlation_samples
from uwbcli.algorithms.selfcal.result import SelfCalResult

__all__ = ["SelfCal", "SelfCalOptions", "SelfCalResult", "self_calibrate",
           "correlation_samples",
           "CHANNEL_FIT_ACCEL_PSD", "KNOWN_SIGMA_M", "SOLVERS", "BIAS_CORRECTIONS", "Solver", "BiasCorrection"]
