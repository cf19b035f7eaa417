"""The validation figure: experiment (red dots) against both models (black lines), per channel."""

from __future__ import annotations

from pathlib import Path

from cylsweep.experiment.validate import Validation
from cylsweep.model.equations import CHANNELS
from cylsweep.plumbing.figures import PLAIN, new_figure, save

#: (label, unit, factor from SI) of each channel in the figure.
DISPLAY = {
    "s": ("displacement s", "mm", 1e3),
    "v": ("velocity v", "mm/s", 1e3),
    "p_cap": ("cap pressure p_cap", "MPa", 1e-6),
    "p_rod": ("rod pressure p_rod", "MPa", 1e-6),
    "f": ("driving force f", "N", 1.0),
}
LINES = {"conventional": "--", "proposed": "-"}


def validation_figure(result: Validation, stem: Path) -> list[Path]:
    """Write `stem`.png and `stem`.svg: one panel per channel, time in seconds."""
    fig = new_figure(7.5, 9.0)
    axes = fig.subplots(len(CHANNELS), 1, sharex=True)
    t = result.time - result.time[0]
    for ax, channel in zip(axes, CHANNELS, strict=True):
        label, unit, factor = DISPLAY[channel]
        j = CHANNELS.index(channel)
        ax.plot(t, result.measured[:, j] * factor, ".", color="red", ms=1.5, label="experiment")
        fits = []
        for model, run in result.runs.items():
            ax.plot(t, run.outputs[:, j] * factor, LINES[model], color="black", lw=0.9, label=model)
            fit = result.fit[model][channel]
            fits.append(f"{model} {'n/a' if fit is None else f'{fit:.1f} %'}")
        ax.set_ylabel(f"{channel} [{unit}]")
        ax.set_title(f"{label}: FIT {', '.join(fits)}", loc="left")
        if result.t_end < result.time[-1]:
            ax.axvline(result.t_end - result.time[0], color="gray", lw=0.6, label="T_e")
    axes[0].legend(loc="lower right", frameon=True, ncol=3, markerscale=4)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{Path(result.source).name}: experiment (red) vs. models (black)", **PLAIN)
    return save(fig, stem)
