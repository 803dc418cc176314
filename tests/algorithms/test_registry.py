"""The method registry's table says what each class says of itself, and looking up names imports nothing."""

from __future__ import annotations

import subprocess
import sys

from uwbcli.algorithms import METHODS, PAPER_METHOD_NAMES, REGISTRY, STREAMING_METHOD_NAMES


def test_table_matches_the_classes():
    for name, (_, _, family) in METHODS.items():
        cls = REGISTRY[name]
        assert cls.name == name and cls.family == family
    assert PAPER_METHOD_NAMES == ["ils", "ds", "dsrm", "ils-c", "ekf", "ekf-ec", "ekf-c", "ckf", "ckf-c"]
    assert "selfcal" not in STREAMING_METHOD_NAMES and len(REGISTRY) == len(METHODS) == 10


def test_names_import_no_method_and_an_ils_run_no_filter():
    code = ("import sys; import uwbcli.cli.localize; from uwbcli.algorithms import METHOD_NAMES\n"
            "print(sorted(m for m in ('numpy', 'numba', 'uwbcli.algorithms.ekf') if m in sys.modules))\n"
            "from uwbcli.algorithms import REGISTRY; REGISTRY['ils']\n"
            "print(sorted(m for m in ('numba', 'uwbcli.algorithms.ekf', 'uwbcli.algorithms.ils') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]"
    assert out[1] == "['uwbcli.algorithms.ils']"
