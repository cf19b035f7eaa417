"""Shared figure plumbing: one look, and saving PNG plus, by default, a vector format.

Figures are made without pyplot (`matplotlib.figure.Figure`), so a library call never
touches the backend of a running notebook; the command line selects the headless backend
itself (`cylsweep.cli.main`).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from cylsweep.names import FIGURE_FORMATS, VECTOR_FORMAT  # noqa: F401 (offered here too)
from cylsweep.plumbing.outputs import replacing

STYLE = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "figure.dpi": 110,
    "savefig.dpi": 130,
    "svg.fonttype": "none",
}

#: Keyword arguments for a title or label that holds text from a file or a config: shown as
#: written, never parsed as mathtext (a `$` in a file name would otherwise fail the figure).
PLAIN = {"parse_math": False}

#: The formats a figure can be saved in; VECTOR_FORMAT, written beside every PNG (the FIT maps
#: write it only on request), is one of them.
FORMATS = FIGURE_FORMATS


class StyledFigure(Figure):
    """A `Figure` that draws in the house style, and shows itself as PNG in a notebook
    whatever the notebook's matplotlib backend."""

    def _repr_png_(self) -> bytes:
        return png_bytes(self)


def new_figure(width: float, height: float, layout: str | None = "constrained") -> Figure:
    """A figure in the house style, not registered with pyplot (so never shown twice).

    `layout=None` for a figure that places its axes itself (no layout engine at draw time).
    """
    with plt.rc_context(STYLE):
        return StyledFigure(figsize=(width, height), layout=layout)


def save(fig: Figure, stem: Path, formats: Sequence[str] = FORMATS) -> list[Path]:
    """Write `stem`.png and `stem`.svg (or the `formats` given); returns the paths. Closes
    the figure.

    Each file is written beside its target and renamed onto it, or removed on an error.
    """
    paths = []
    try:
        with plt.rc_context(STYLE):
            for ext in formats:
                path = stem.with_suffix(f".{ext}")
                with replacing(path) as tmp:
                    fig.savefig(tmp, format=ext)
                paths.append(path)
    finally:
        plt.close(fig)
    return paths


def figure_bytes(fig: Figure, fmt: str = "png") -> bytes:
    """The figure as the bytes of a `fmt` file; does not close it."""
    buf = io.BytesIO()
    with plt.rc_context(STYLE):
        fig.savefig(buf, format=fmt)
    return buf.getvalue()


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG bytes (for embedding); does not close it."""
    return figure_bytes(fig, "png")
