"""Every method's accuracy on the simulated paper scenario (seed 0), against bounds set from measurements.

Measured (seed 0; docs/algorithms.md): see UNCALIBRATED / CALIBRATED below, bound = measured + margin.
"""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms import PAPER_METHOD_NAMES, REGISTRY
from uwbcli.simulate import ChannelErrors, Scenario

from .conftest import make_case

# method: (measured RMSE m, bound m)
UNCALIBRATED = {"ils": (0.666, 0.75), "ds": (1.429, 1.65), "dsrm": (0.462, 0.55), "ils-c": (0.404, 0.48),
                "ekf": (0.651, 0.75), "ekf-ec": (0.235, 0.30), "ekf-c": (0.378, 0.45), "ckf": (0.651, 0.75),
                "ckf-c": (0.378, 0.45)}
CALIBRATED = {"ils": (0.125, 0.15), "ds": (0.238, 0.28), "dsrm": (0.132, 0.16), "ils-c": (0.141, 0.17),
              "ekf": (0.080, 0.10), "ekf-ec": (0.089, 0.11), "ekf-c": (0.081, 0.10), "ckf": (0.080, 0.10),
              "ckf-c": (0.081, 0.10)}


def _run(case, name):
    est = REGISTRY[name](case.anchors, None, case.anchor_ids)
    return est.run(case.t, case.ranges)


@pytest.mark.parametrize("name", PAPER_METHOD_NAMES)
def test_rmse_uncalibrated(paper, name):
    rmse = paper.rmse(_run(paper, name))
    assert rmse < UNCALIBRATED[name][1], f"{name}: {rmse:.3f} m"


@pytest.mark.parametrize("name", PAPER_METHOD_NAMES)
def test_rmse_calibrated(paper_calibrated, name):
    rmse = paper_calibrated.rmse(_run(paper_calibrated, name))
    assert rmse < CALIBRATED[name][1], f"{name}: {rmse:.3f} m"


def test_paper_findings_uncalibrated(paper):
    """DSRM is the best model-free method without calibration except ILS-C; the common bias helps the filters."""
    r = {name: paper.rmse(_run(paper, name)) for name in PAPER_METHOD_NAMES}
    assert r["dsrm"] < r["ils"] and r["dsrm"] < r["ds"]
    assert r["ekf-c"] < r["ekf"] and r["ckf-c"] < r["ckf"]
    assert abs(r["ekf-c"] - r["ckf-c"]) < 0.02


def test_ils_within_20_percent_of_crlb(paper_calibrated):
    """With the true calibration, ILS is near the Cramer-Rao bound sqrt(trace(J^-1)), J = sum u u^T / s^2."""
    case = paper_calibrated
    s = np.array([case.sim.errors[("T0", a)].noise_std_m / (1 + case.sim.errors[("T0", a)].scale_factor_error)
                  for a in case.anchor_ids])
    d = case.truth[:, None, :] - case.anchors[None]
    u = d / np.linalg.norm(d, axis=2, keepdims=True)
    J = np.einsum("nmi,nmj,m->nij", u, u, 1 / s ** 2)
    crlb = float(np.sqrt(np.mean(np.trace(np.linalg.inv(J), axis1=1, axis2=2))))
    rmse = case.rmse(_run(case, "ils"))
    assert rmse < 1.2 * crlb, (rmse, crlb)
    assert rmse > 0.8 * crlb  # and not suspiciously below it


@pytest.mark.parametrize("name", ["ils-c", "ekf-c", "ckf-c"])
def test_common_bias_converges_to_injected(name):
    bias = 0.35
    errors = {("T0", a): ChannelErrors(0.0, bias, 0.1) for a in ("A0", "A1", "A2")}
    case = make_case(Scenario(seed=5, errors=errors))
    out = _run(case, name)
    late = case.t > case.t[0] + 20.0
    estimate = float(np.median(out["bias"][late]))
    assert abs(estimate - bias) < 0.05, estimate
    assert case.rmse(out) < 0.2
