"""Many inputs at once: globs expanded (quoted patterns too), one output per input in a folder, the point a
file name names.

The naming rule (docs/many-logs.md): with an output folder (``-o DIR/``, the trailing slash
saying it is one, or ``--out-dir DIR``), input ``path/to/NAME.EXT`` is written to ``DIR/NAME.OUT``, OUT
the output format's extension. Two inputs with the same NAME, or an output that is one of the inputs (or the
site, calibration ... file), are refused before anything is read.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Sequence

from uwbcli.errors import UwbError
from uwbcli.io.streams import file_identity, refuse_input_as_output

GLOB_CHARS = "*?["  # a pattern has one of these (a str test: no regex to compile at import)


def expand_inputs(args: Sequence[str]) -> list[str]:
    """Every input a command line names: a path as given, a pattern (``*``, ``?``, ``[...]``, ``**`` for any
    depth) that is not itself an existing file as its matches sorted by path (files, and ROS 2 bag folders, as
    the shell's expansion gives them), ``-`` for stdin (alone). A
    pattern that matches nothing, or a file named twice (also as ``./x``, a symlink or a hard link:
    :func:`~uwbcli.io.streams.file_identity`), is an error."""
    out: list[str] = []
    for arg in args:
        if arg != "-" and any(c in arg for c in GLOB_CHARS) and not os.path.exists(arg):
            import glob  # only a pattern needs it

            from uwbcli.io.ros_types import is_ros2_dir

            # files, and the folders that are ROS 2 bags (what the shell's own expansion gives), not the files in one
            found = glob.glob(arg, recursive=True)
            bags = [m for m in found if is_ros2_dir(m)]
            inside = tuple(os.path.join(b, "") for b in bags)
            files = [m for m in found if not os.path.isdir(m) and not (inside and m.startswith(inside))]
            matches = sorted([*bags, *files])
            if not matches:
                raise UwbError("no file matches this pattern", source=arg)
            out.extend(matches)
        else:
            out.append(arg)
    if "-" in out and len(out) > 1:
        raise UwbError("stdin (-) cannot be one of several inputs")
    seen: dict[tuple[int, int] | str, str] = {}
    for path in out:
        key = file_identity(path) if path != "-" else path  # a hard link too: its data counted twice
        if key in seen:
            raise UwbError(f"given twice (also as {seen[key]})", source=path)
        seen[key] = path
    return out


def is_folder_output(output: str | None) -> bool:
    """``-o DIR/`` (a trailing slash): one output per input inside DIR (an existing directory without the
    slash stays what it is for one input: not a file name, an error)."""
    return output is not None and output != "-" and output.endswith(("/", os.sep))


def output_folder(output: str | None, out_dir: str | None, inputs: Sequence[str], what: str = "-o") -> str | None:
    """The folder the outputs go to (``--out-dir`` or a folder ``-o``), or None for the one output ``-o`` of a
    single input. Several inputs without a folder are an error (their outputs would mix)."""
    if out_dir is not None and output not in (None, "-"):
        raise UwbError("give -o or --out-dir, not both")
    folder = out_dir if out_dir is not None else output if is_folder_output(output) else None
    if folder is None and len(inputs) > 1:
        raise UwbError(f"{len(inputs)} inputs need an output folder: {what} DIR/ or --out-dir DIR "
                       "(each input's output is DIR/<input name>.<format>)")
    return folder


def unique_names(inputs: Sequence[str], folder: str, suffix: str = "") -> list[str]:
    """``folder/<input stem><suffix>`` for each input (a file, or with no suffix a folder of its own: bench's
    plots); two inputs with one stem are refused, one line, before any work."""
    by_name: dict[str, str] = {}
    paths = []
    for path in inputs:
        name = os.path.splitext(os.path.basename(path))[0] + suffix
        if name in by_name:
            raise UwbError(f"{path} and {by_name[name]} would both be written to {os.path.join(folder, name)}: "
                           "rename one, or run them separately", source=folder)
        by_name[name] = path
        paths.append(os.path.join(folder, name))
    return paths


def output_paths(inputs: Sequence[str], folder: str, extension: str,
                 also_inputs: Iterable[str | None] = (), range_log: bool = False) -> list[str]:
    """``folder/<input stem>.<extension>`` for each input (the folder is created); refused: two inputs with one
    stem, stdin (no name), an output that is an input or one of ``also_inputs``, a recording, or unless the
    outputs are range logs themselves (``range_log``) a range log (without --force:
    :mod:`uwbcli.io.recording_guard`; checked again as each is written), all before any work."""
    if "-" in inputs:
        raise UwbError("stdin (-) has no name to write DIR/<name> from: give -o FILE")
    paths = unique_names(inputs, folder, f".{extension}")
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise UwbError("is not a directory (the output folder)", source=folder)
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as err:
        raise UwbError(f"cannot create the output folder: {err.strerror}", source=folder) from None
    others = [*inputs, *also_inputs]
    for out in paths:
        refuse_input_as_output(out, others, range_log=range_log)  # and a recording, a range log (a sibling)
    return paths


def compile_point_pattern(pattern: str) -> re.Pattern[str]:
    """``--point-from-filename REGEX``: compiled (ValueError with the reason when it is not a regex)."""
    try:
        return re.compile(pattern)
    except re.error as err:
        raise ValueError(f"not a regular expression: {err}") from None


def point_from_filename(pattern: re.Pattern[str], path: str) -> str:
    """The reference point a file name names: the group ``point`` of ``pattern`` (searched in the file's base
    name), else its first group, else the whole match; a valid point id, or an error naming the file."""
    from uwbcli.model import id_problem

    name = os.path.basename(path)
    found = pattern.search(name)
    if found is None:
        raise UwbError(f"the file name does not match --point-from-filename {pattern.pattern!r}", source=path)
    if "point" in pattern.groupindex:
        point = found.group("point")
    elif pattern.groups:
        point = found.group(1)
    else:
        point = found.group(0)
    problem = id_problem(point or "", "point")
    if problem:
        raise UwbError(f"--point-from-filename: {problem}", source=path)
    return point
