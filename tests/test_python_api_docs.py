"""Every python snippet of docs/python-api.md runs, in order, in one namespace, on a copy of the shipped samples
(from a temporary folder, so the files the snippets write land there), with stdout captured."""

from __future__ import annotations

import contextlib
import io
import os
import re
import shutil
import sys

import pytest

from tests.conftest import REPO, SAMPLES

DOC = REPO / "docs" / "python-api.md"


def snippets() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)


def test_the_doc_has_snippets_for_every_function():
    from uwbcli import api

    code = "\n".join(snippets())
    for name in api.__all__:
        if name != "track_frame":  # used inside read_track / localize
            assert f"api.{name}(" in code, name


@pytest.mark.slow
def test_every_snippet_runs(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    import matplotlib

    shutil.copytree(SAMPLES, tmp_path / "samples")
    monkeypatch.chdir(tmp_path)
    bindir = os.path.dirname(sys.executable)  # `uwb` of this venv for the snippets' subprocess calls
    monkeypatch.setenv("PATH", bindir + os.pathsep + os.environ.get("PATH", ""))
    backend = matplotlib.get_backend()
    namespace: dict = {"__name__": "__doc_snippets__"}
    out = io.StringIO()
    for k, code in enumerate(snippets()):
        with contextlib.redirect_stdout(out):
            exec(compile(code, f"{DOC.name} snippet {k + 1}", "exec"), namespace)  # noqa: S102 - the doc's code
    printed = out.getvalue()
    assert "['t', 'tag', 'point', 'A0', 'A1', 'A2']" in printed
    assert "uwb-calibration/1" in printed
    assert "['biases', 'error_cdf', 'error_time', 'time_per_epoch', 'tracks']" in printed
    assert (tmp_path / "error_cdf.svg").read_bytes().lstrip().startswith(b"<?xml")
    assert (tmp_path / "tracks.png").read_bytes()[:4] == b"\x89PNG"
    assert matplotlib.get_backend() == backend  # the figures did not switch the backend
