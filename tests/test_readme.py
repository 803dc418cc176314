"""The README's set-up commands are the ones CI runs, and the samples they name exist."""

from __future__ import annotations

import re

from tests.conftest import REPO


def _commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    setup = text.split("## Set up", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```sh\n(.*?)\n```", setup, re.S)


def test_ci_runs_exactly_the_readme_test_command():
    install_and_run, install_and_test = _commands()
    ci = [line for line in (REPO / ".ci" / "run").read_text().strip().splitlines() if not line.startswith("#")]
    # the test command, as a line of its own, then only the lint and type checks
    assert install_and_test in ci
    assert ci[ci.index(install_and_test) + 1:] == [".venv/bin/ruff check .", ".venv/bin/mypy"]


def test_the_main_job_names_shipped_samples():
    install_and_run, _ = _commands()
    for path in re.findall(r"samples/\S+", install_and_run):
        assert (REPO / path).exists(), path
