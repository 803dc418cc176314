"""Docs that run: every `uwb` command in a code block of README.md and docs/*.md runs on the shipped samples.

A command is a line of a fenced block, or of an indented (4+ spaces) block, that starts with ``uwb `` (a
trailing ``\\`` joins the next line); pipes run through the shell. Each document's commands run in order in one
temporary workspace holding a copy of ``samples/`` and, at the top level, the simulated sample under the names
the tutorials use (``site.json``, ``walk.mcap``, ``walk.csv``, ``truth.csv``, ``path.csv``, ``errors.json``), so
a command that writes ``cal.json`` feeds the next one that reads it.

What a doc says about a command, in its trailing comment (documented in docs/reliability.md, "Docs that run"):

- ``# exit N``: the command is expected to exit N (otherwise 0);
- ``# hardware``: it needs a board or recordings made with one (skipped; so is every ``--port`` / ``--list-ports``);
- ``# your data``: it names files the reader has and the repository does not (skipped).

A synopsis (``uwb bench LOG --site SITE [--truth ...]``: upper-case placeholders, brackets or ``...``), a line
of output (``uwb record: 420 epochs ...``) and a list of subcommands (``uwb plan    what it does``) are not
commands.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import REPO, SAMPLES

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
TOP_LEVEL = {"site.json": "site.json", "walk.mcap": "walk.mcap", "walk.csv": "walk.csv", "truth.csv": "truth.csv",
             "path.csv": "path.csv", "errors.json": "errors.json"}
FENCE = re.compile(r"^\s*(```|~~~)")
OUTPUT_LINE = re.compile(r"^uwb [a-z-]+(:|\s{2,})")  # "uwb record: 420 epochs ..." printed; "uwb plan    what"
PLACEHOLDER = re.compile(r"^[A-Z]+(\.[a-z]+)?(\.\.\.)?$")  # LOG, SITE, TRUTH.csv, P.mcap... (not A0, T1, P03)
EXIT = re.compile(r"#.*\bexit (\d+)")


@dataclass
class DocCommand:
    doc: str
    line: int
    command: str  # without the trailing comment
    comment: str
    kind: str  # "run", "hardware", "your data"
    expect: int = 0

    def __str__(self) -> str:
        return f"{self.doc}:{self.line}"


def _split_comment(text: str) -> tuple[str, str]:
    """The command and its trailing ``# ...`` comment (a ``#`` inside quotes is kept)."""
    quote = None
    for i, ch in enumerate(text):
        if ch in "'\"" and quote in (None, ch):
            quote = None if quote else ch
        elif ch == "#" and quote is None and (i == 0 or text[i - 1].isspace()):
            return text[:i].rstrip(), text[i:]
    return text.rstrip(), ""


def _code_lines(text: str) -> list[tuple[int, str]]:
    """(line number, text) of every line in a fenced block or an indented block."""
    out = []
    fenced = False
    for n, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line):
            fenced = not fenced
            continue
        if fenced or line.startswith("    "):
            out.append((n, line))
    return out


def doc_commands(docs: list[Path] = DOCS) -> list[DocCommand]:
    found = []
    for doc in docs:
        lines = _code_lines(doc.read_text())
        k = 0
        while k < len(lines):
            n, line = lines[k]
            k += 1
            text = line.strip().removeprefix("$ ")
            if not text.startswith("uwb ") or OUTPUT_LINE.match(text):
                continue
            while text.endswith("\\") and k < len(lines):
                text = text[:-1].rstrip() + " " + lines[k][1].strip()
                k += 1
            command, comment = _split_comment(text)
            bare = re.sub(r"'[^']*'|\"[^\"]*\"", "", command)
            if "[" in bare or "..." in bare or any(PLACEHOLDER.match(w) for w in re.split(r"[\s=,|]+", bare)):
                continue  # a synopsis
            kind = "run"
            if "--port" in command or "--list-ports" in command or "hardware" in comment:
                kind = "hardware"
            elif "your data" in comment:
                kind = "your data"
            match = EXIT.search(comment)
            found.append(DocCommand(doc.relative_to(REPO).as_posix(), n, command, comment, kind,
                                    int(match.group(1)) if match else 0))
    return found


def _workspace(root: Path) -> Path:
    shutil.copytree(SAMPLES, root / "samples")
    for name, source in TOP_LEVEL.items():
        shutil.copy(SAMPLES / "sim" / source, root / name)
    return root


COMMANDS = doc_commands()


def test_the_docs_have_commands_to_run():
    assert sum(c.kind == "run" for c in COMMANDS) >= 20
    assert any(c.kind == "hardware" for c in COMMANDS)


@pytest.mark.slow
@pytest.mark.parametrize("doc", sorted({c.doc for c in COMMANDS if c.kind == "run"}))
def test_every_documented_command_runs(doc, tmp_path):
    work = _workspace(tmp_path)
    env = dict(os.environ)
    env.pop("PYTHONUNBUFFERED", None)
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    failures = []
    for c in (c for c in COMMANDS if c.doc == doc and c.kind == "run"):
        p = subprocess.run(["bash", "-o", "pipefail", "-c", c.command], cwd=work, env=env, capture_output=True,
                           timeout=900)
        if p.returncode != c.expect:
            tail = p.stderr.decode(errors="replace").strip().splitlines()[-3:]
            failures.append(f"{c}: `{c.command}` exited {p.returncode}, the doc implies {c.expect}: {tail}")
    assert not failures, "\n".join(failures)
