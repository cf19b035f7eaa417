"""Shared figure plumbing: a headless backend, one look, and saving PNG plus a vector format."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display anywhere this runs; must precede pyplot

import matplotlib.pyplot as plt
from matplotlib.figure import Figure

STYLE = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "figure.dpi": 110,
    "savefig.dpi": 130,
    "svg.fonttype": "none",
}

#: The vector format written beside every PNG.
VECTOR_FORMAT = "svg"


def new_figure(width: float, height: float) -> Figure:
    with plt.rc_context(STYLE):
        return plt.figure(figsize=(width, height), layout="constrained")


def save(fig: Figure, stem: Path) -> list[Path]:
    """Write `stem`.png and `stem`.svg; returns both paths. Closes the figure."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    with plt.rc_context(STYLE):
        for ext in ("png", VECTOR_FORMAT):
            path = stem.with_suffix(f".{ext}")
            tmp = path.with_name(f".{path.name}.part")
            fig.savefig(tmp, format=ext)
            tmp.replace(path)
            paths.append(path)
    plt.close(fig)
    return paths


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG bytes (for embedding); does not close it."""
    buf = io.BytesIO()
    with plt.rc_context(STYLE):
        fig.savefig(buf, format="png")
    return buf.getvalue()
