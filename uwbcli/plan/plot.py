"""`uwb plan`'s heat map (matplotlib, the optional ``plot`` extra): the bound over the room, the anchors,
the suggested ones."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from uwbcli.errors import UwbError, reader_left
from uwbcli.io.streams import open_binary_output


def have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def map_format(path: str) -> str:
    """The image format of the map at ``path``, from its suffix (none: png); one matplotlib cannot write is a
    :class:`UwbError` naming the file (the CLI asks before the bound is computed, as other outputs are checked)."""
    import os

    from matplotlib.figure import Figure

    fmt = os.path.splitext(path)[1].lower().lstrip(".") or "png"
    if fmt not in Figure().canvas.get_supported_filetypes():
        raise UwbError(f"cannot tell an image format from the suffix .{fmt} (png, svg, pdf)", source=path)
    return fmt


def write_map(path: str, x: np.ndarray, y: np.ndarray, bound: np.ndarray, anchors: np.ndarray,
              anchor_ids: Sequence[str], added: np.ndarray, title: str) -> None:
    """A heat map of ``bound`` (ny, nx) over the cell centres x, y; the format from the suffix (png, svg, pdf).
    Drawn on a :class:`~matplotlib.figure.Figure` directly: the global backend is left alone."""
    from matplotlib.figure import Figure

    fmt = map_format(path)
    fig = Figure(figsize=(7, 5.5), dpi=110)
    ax = fig.subplots()
    dx = (x[1] - x[0]) if len(x) > 1 else 1.0
    dy = (y[1] - y[0]) if len(y) > 1 else 1.0
    extent = (x[0] - dx / 2, x[-1] + dx / 2, y[0] - dy / 2, y[-1] + dy / 2)
    im = ax.imshow(np.ma.masked_invalid(bound), origin="lower", extent=extent, cmap="viridis", aspect="equal")
    fig.colorbar(im, ax=ax, label="position CRLB (m, horizontal RMS)")
    ax.scatter(anchors[:, 0], anchors[:, 1], marker="^", s=70, c="red", edgecolors="white", label="anchors")
    for a, p in zip(anchor_ids, anchors):
        ax.annotate(a, (p[0], p[1]), textcoords="offset points", xytext=(4, 4), color="white", fontsize=8)
    if len(added):
        ax.scatter(added[:, 0], added[:, 1], marker="*", s=140, c="orange", edgecolors="black", label="suggested")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    try:
        with open_binary_output(path) as out:  # the one output rule (io/streams.py): atomic, special files in place
            fig.savefig(out, format=fmt, bbox_inches="tight")
    except OSError as err:
        if reader_left(err):  # `-o - | head`: stdout's reader left, a quiet exit 0 (cli.main), not an error
            raise
        raise UwbError(f"cannot write the map: {err.strerror}", source=path) from None
