"""The localization methods: one registry from a name ("ckf-c") to an :class:`Estimator` class.

Model-free (one epoch at a time): ils, ds, dsrm, ils-c. Constant-velocity Kalman filters: ekf, ekf-ec, ekf-c,
ckf, ckf-c (the paper's nine). Beyond the paper: selfcal, a batch estimate of a whole log with every channel's
errors (docs/selfcal.md); it cannot run on a live stream.

The registry imports a method's module when the method is first looked up: the names (``METHOD_NAMES``, what
``--algo`` lists) cost nothing, so ``uwb localize --help`` loads neither numpy nor the filters' compiler, and an
ILS run does not load the filters (tests/algorithms/test_registry.py keeps the table below true).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Literal

from uwbcli.algorithms.base import Estimator, Tuning

if TYPE_CHECKING:
    import numpy as np

Family = Literal["model-free", "filter", "batch"]

# name -> (module under uwbcli.algorithms, class, family); the paper's nine first, in its order
METHODS: dict[str, tuple[str, str, Family]] = {
    "ils": ("ils", "ILS", "model-free"),
    "ds": ("ds", "DS", "model-free"),
    "dsrm": ("dsrm", "DSRM", "model-free"),
    "ils-c": ("ils", "ILSC", "model-free"),
    "ekf": ("ekf", "EKF", "filter"),
    "ekf-ec": ("ekf", "EKFEC", "filter"),
    "ekf-c": ("ekf", "EKFC", "filter"),
    "ckf": ("ckf", "CKF", "filter"),
    "ckf-c": ("ckf", "CKFC", "filter"),
    "selfcal": ("selfcal", "SelfCal", "batch"),
}


class _Registry(Mapping[str, type[Estimator]]):
    """``REGISTRY[name]``: the method's class, its module imported on first use."""

    def __getitem__(self, name: str) -> type[Estimator]:
        module, cls, _ = METHODS[name]
        found: type[Estimator] = getattr(importlib.import_module(f"uwbcli.algorithms.{module}"), cls)
        return found

    def __iter__(self) -> Iterator[str]:
        return iter(METHODS)

    def __len__(self) -> int:
        return len(METHODS)


REGISTRY: Mapping[str, type[Estimator]] = _Registry()
METHOD_NAMES: list[str] = list(METHODS)
PAPER_METHOD_NAMES: list[str] = METHOD_NAMES[:9]
STREAMING_METHOD_NAMES: list[str] = [name for name, (_, _, family) in METHODS.items() if family != "batch"]


def make_estimator(name: str, anchors: np.ndarray, tuning: Tuning | None = None, anchor_ids: list[str] | None = None
                   ) -> Estimator:
    """A new estimator of method ``name`` for one tag (KeyError for an unknown name)."""
    return REGISTRY[name](anchors, tuning, anchor_ids)


__all__ = ["METHODS", "REGISTRY", "METHOD_NAMES", "PAPER_METHOD_NAMES", "STREAMING_METHOD_NAMES", "Estimator",
           "Family", "Tuning", "make_estimator"]
