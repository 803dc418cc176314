"""The localize stage's rules about a method name: its class, its track's columns, whether it can be smoothed."""

from __future__ import annotations

from typing import TYPE_CHECKING

from uwbcli.algorithms import METHOD_NAMES, REGISTRY
from uwbcli.errors import UwbError, UwbUsageError
from uwbcli.model.record import FrozenRecord

if TYPE_CHECKING:
    from uwbcli.algorithms import Estimator, Tuning
    from uwbcli.model import Site

BASE_COLUMNS = ["t", "tag", "x", "y"]  # every track starts with these (docs/formats.md), the method's own follow


class SmoothNeedsFilterError(UwbError):
    """``--smooth`` asked of a method that is not a filter (the CLI makes it a usage error, exit 2)."""


def method_class(method: str) -> type[Estimator]:
    try:
        return REGISTRY[method]
    except KeyError:
        raise UwbError(f"unknown method {method!r} (known: {', '.join(METHOD_NAMES)})") from None


def estimator_columns(est: Estimator) -> list[str]:
    """The columns of a track an estimator gives: t, tag, x, y, then the estimator's own."""
    return BASE_COLUMNS + est.columns


def estimator_tuning(tuning: Tuning | None, calibrated: bool) -> Tuning:
    """The tuning the localize stage builds a method's estimators with, for ranges that a calibration table was
    applied to, for every channel (``calibrated``), or not: ``tuning`` with the integrity test's
    ``calibrated_sigma_m`` (integrity.py, the test's sigma) the bias sigma such a table leaves
    (:func:`~uwbcli.algorithms.channel_sigma.channel_sigmas`: 0.05 m, or ``channel_sigma``'s), or None (the
    floor)."""
    from uwbcli.algorithms import Tuning
    from uwbcli.algorithms.channel_sigma import channel_sigmas

    tuning = tuning or Tuning()
    left = channel_sigmas(tuning, True)[0] if calibrated else None
    if left == tuning.integrity.calibrated_sigma_m:
        return tuning
    return tuning.replace(integrity=tuning.integrity.replace(calibrated_sigma_m=left))


def track_columns(method: str, site: Site, tuning: Tuning | None = None) -> list[str]:
    """The columns of a track of ``method`` on ``site``: t, tag, x, y, then the method's own (``tuning`` can
    add some: ``rejected`` with a robust loss)."""
    return estimator_columns(method_class(method)(site.anchor_xy(), tuning, site.anchor_ids))


# The methods whose fix of an epoch depends on that epoch's ranges alone (a model-free ``run`` is a vectorised
# ``solve``, its times and tag unused, and these keep no state from one call to the next): epochs of any tags can
# share one ``run``. Not ds: it picks between its two roots by nearness to the tag's previous fix (its
# ``last_fix``). This is a property of the estimator class and belongs on it (uwbcli/algorithms/, another
# engineer's this round): tests/algorithms/test_pipeline.py checks each one listed on a multi-tag log.
MEMORYLESS = frozenset({"ils", "ils-c", "dsrm"})


def memoryless(cls: type[Estimator]) -> bool:
    """Whether a method solves each epoch on its own, keeping nothing from one epoch to the next
    (:data:`MEMORYLESS`), so that epochs of any tags can share one ``run``."""
    return cls.family == "model-free" and cls.name in MEMORYLESS


def can_smooth(method: str) -> bool:
    """Whether ``method`` keeps the per-epoch history a Rauch-Tung-Striebel smoother needs (the filters)."""
    return method_class(method).family == "filter"


def check_smooth_flag(smooth: object) -> bool:
    """``smooth`` is a bool (the API's ``smooth="no"`` or ``1`` would otherwise be taken as true): a usage
    error otherwise; a numpy bool passes."""
    numpy_bool = getattr(getattr(smooth, "dtype", None), "kind", None) == "b" and getattr(smooth, "shape", None) == ()
    if not (isinstance(smooth, bool) or numpy_bool):
        raise UwbUsageError(f"must be True or False, got {smooth!r}", field="--smooth")
    return bool(smooth)


def check_smooth(method: str, smooth: bool) -> None:
    """The one rule of smoothing: only a filter can be smoothed (:class:`SmoothNeedsFilterError` otherwise);
    ``smooth`` a bool (:func:`check_smooth_flag`)."""
    if check_smooth_flag(smooth) and not can_smooth(method):
        filters = ", ".join(n for n in METHOD_NAMES if can_smooth(n))
        raise SmoothNeedsFilterError(f"--smooth applies to the filter methods ({filters}), not to {method}")


class MethodInfo(FrozenRecord):
    """What ``uwb methods`` lists of one method."""

    name: str
    family: str
    equations: str
    columns: list[str]  # its own columns, after BASE_COLUMNS (each once)
    summary: str

    def __init__(self, name: str, family: str, equations: str, columns: list[str], summary: str) -> None:
        self._init(name=name, family=family, equations=equations, columns=columns, summary=summary)


def method_catalogue() -> list[MethodInfo]:
    """Every registered method in registry order, its own columns read off an estimator on a toy site."""
    import numpy as np

    out = []
    for name, cls in REGISTRY.items():
        est = cls(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), None, ["<anchor>"] * 3)
        out.append(MethodInfo(name, cls.family, cls.equations, list(dict.fromkeys(est.columns)), cls.summary))
    return out
