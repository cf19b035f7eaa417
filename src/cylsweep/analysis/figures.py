"""Shared figure plumbing: a headless backend, one look, and saving PNG plus a vector format."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display anywhere this runs; must precede pyplot

import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from cylsweep.runtime.outputs import replacing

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

#: The vector format written beside every PNG.
VECTOR_FORMAT = "svg"


def new_figure(width: float, height: float) -> Figure:
    with plt.rc_context(STYLE):
        return plt.figure(figsize=(width, height), layout="constrained")


def save(fig: Figure, stem: Path) -> list[Path]:
    """Write `stem`.png and `stem`.svg; returns both paths. Closes the figure.

    Each file is written beside its target and renamed onto it, or removed on an error.
    """
    paths = []
    try:
        with plt.rc_context(STYLE):
            for ext in ("png", VECTOR_FORMAT):
                path = stem.with_suffix(f".{ext}")
                with replacing(path) as tmp:
                    fig.savefig(tmp, format=ext)
                paths.append(path)
    finally:
        plt.close(fig)
    return paths


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG bytes (for embedding); does not close it."""
    buf = io.BytesIO()
    with plt.rc_context(STYLE):
        fig.savefig(buf, format="png")
    return buf.getvalue()
