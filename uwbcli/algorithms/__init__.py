"""The localization methods: one registry from a name ("ckf-c") to an :class:`Estimator` class.

Model-free (one epoch at a time): ils, ds, dsrm, ils-c. Constant-velocity Kalman filters: ekf, ekf-ec, ekf-c,
ckf, ckf-c (the paper's nine). Beyond the paper: selfcal, a batch estimate of a whole log with every channel's
errors (docs/selfcal.md); it cannot run on a live stream. Importing this package imports numpy (the CLI
imports it only when a command runs).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uwbcli.algorithms.base import Estimator, Tuning
from uwbcli.algorithms.ckf import CKF, CKFC
from uwbcli.algorithms.ds import DS
from uwbcli.algorithms.dsrm import DSRM
from uwbcli.algorithms.ekf import EKF, EKFC, EKFEC
from uwbcli.algorithms.ils import ILS, ILSC
from uwbcli.algorithms.selfcal import SelfCal

if TYPE_CHECKING:
    import numpy as np

PAPER_METHODS: tuple[type[Estimator], ...] = (ILS, DS, DSRM, ILSC, EKF, EKFEC, EKFC, CKF, CKFC)
ALL_METHODS: tuple[type[Estimator], ...] = (*PAPER_METHODS, SelfCal)
REGISTRY: dict[str, type[Estimator]] = {cls.name: cls for cls in ALL_METHODS}
METHOD_NAMES: list[str] = list(REGISTRY)
PAPER_METHOD_NAMES: list[str] = [cls.name for cls in PAPER_METHODS]
STREAMING_METHOD_NAMES: list[str] = [name for name, cls in REGISTRY.items() if cls.family != "batch"]


def make_estimator(name: str, anchors: np.ndarray, tuning: Tuning | None = None, anchor_ids: list[str] | None = None
                   ) -> Estimator:
    """A new estimator of method ``name`` for one tag (KeyError for an unknown name)."""
    return REGISTRY[name](anchors, tuning, anchor_ids)


__all__ = ["REGISTRY", "METHOD_NAMES", "PAPER_METHOD_NAMES", "STREAMING_METHOD_NAMES", "Estimator", "Tuning",
           "make_estimator"]
