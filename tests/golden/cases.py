"""The localize runs whose tracks were captured before the architecture move (issue 12), and how to run one.

Each case is the argument list of one ``uwb localize`` run on the shipped samples. ``capture.py`` ran them
once and stored every track column at full precision (the MCAP output's JSON floats) in ``tracks.npz``;
``tests/test_golden_tracks.py`` runs them again in process and compares: statuses equal, numbers within 1e-9.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
SIM = ["samples/sim/walk.csv", "--site", "samples/sim/site.json"]
LIAS = ["samples/lias/dynamic-ranges.csv", "--site", "samples/lias/site.json"]
STATIC = ["samples/lias/static-ranges.csv", "--site", "samples/lias/static-site.json"]
ALL = ["ils", "ds", "dsrm", "ils-c", "ekf", "ekf-ec", "ekf-c", "ckf", "ckf-c", "selfcal"]
FILTERS = ["ekf", "ekf-ec", "ekf-c", "ckf", "ckf-c"]

CASES: dict[str, list[str]] = {}
for algo in ALL:
    CASES[f"sim-{algo}"] = [*SIM, "--algo", algo]
    CASES[f"lias-{algo}"] = [*LIAS, "--algo", algo]
for algo in FILTERS:
    CASES[f"sim-{algo}-gate3"] = [*SIM, "--algo", algo, "--gate", "3"]
    CASES[f"sim-{algo}-smooth"] = [*SIM, "--algo", algo, "--smooth"]
    CASES[f"lias-{algo}-gate3"] = [*LIAS, "--algo", algo, "--gate", "3"]
    CASES[f"static-{algo}"] = [*STATIC, "--algo", algo]
for algo in ["ils", "dsrm", "ils-c", "ds"]:
    CASES[f"sim-{algo}-huber"] = [*SIM, "--algo", algo, "--robust", "huber"]
    CASES[f"lias-{algo}-cauchy"] = [*LIAS, "--algo", algo, "--robust", "cauchy"]
CASES["sim-selfcal-huber"] = [*SIM, "--algo", "selfcal", "--robust", "huber"]
for algo in ["ils-c", "ckf-c", "ekf-ec"]:
    CASES[f"sim-{algo}-cal"] = [*SIM, "--algo", algo, "--calibration", "samples/sim/errors.json"]
CASES["sim-ekf-c-tuned"] = [*SIM, "--algo", "ekf-c", "--accel-psd", "2", "--range-sigma", "0.12",
                            "--bias-prior", "0.3", "--bias-sigma", "0.2", "--bias-walk", "0.001"]
CASES["static-ils"] = [*STATIC, "--algo", "ils"]


def run_case(args: list[str]) -> dict[str, Any]:
    """Run one case in process (click's runner from the repo root) and return its track: column -> list."""
    import os

    from click.testing import CliRunner
    from mcap.reader import make_reader

    from uwbcli.cli.main import cli

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "track.mcap"
        cwd = os.getcwd()
        os.chdir(REPO)
        try:
            result = CliRunner().invoke(cli, ["localize", *args, "-o", str(out)], catch_exceptions=False)
        finally:
            os.chdir(cwd)
        if result.exit_code != 0:
            raise RuntimeError(f"uwb localize {' '.join(args)}: exit {result.exit_code}: {result.output}")
        rows = []
        with open(out, "rb") as fh:
            for _, _channel, message in make_reader(fh).iter_messages(topics=["/uwb/track"]):
                rows.append(json.loads(message.data))
    columns: dict[str, list] = {}
    for row in rows:
        for key, value in row.items():
            columns.setdefault(key, []).append(value)
    return columns
