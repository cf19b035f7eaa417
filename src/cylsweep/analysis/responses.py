"""Time responses of both models at one point, in the units of an experiment (the seed's
figures 5 and 6): conventional as dots, proposed as open circles, and an enlarged panel of the
displacement around its largest difference.

Non-dimensional outputs are turned into mm, mm/s, MPa and N, and time into seconds, with the
scales of a dimensional θ: the seed's experimental θ unless another is given. As in the seed,
only the display changes; the point solved is the non-dimensional (D*, A*, P*).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cylsweep.analysis.evaluate import Evaluation
from cylsweep.model.equations import CHANNELS, MODELS
from cylsweep.model.params import Theta, scales
from cylsweep.plumbing.figures import PLAIN, new_figure

#: Samples per trajectory for the figure and the displacement error (over the test period).
DENSE_SAMPLES = 6000

#: The version of the figure's look: part of the key under which a drawn figure is reused
#: (`Session.worst`), so raise it with any change to what the figure shows.
LOOK = 2

#: channel -> (label, SI-to-display factor)
DISPLAY = {
    "s": ("displacement s [mm]", 1e3),
    "v": ("velocity v [mm/s]", 1e3),
    "p_cap": ("cap pressure p+ [MPa]", 1e-6),
    "p_rod": ("rod pressure p- [MPa]", 1e-6),
    "f": ("force f [N]", 1.0),
}


@dataclass
class Responses:
    """Both models' outputs at one point in display units, NaN after each model's t_e."""

    t: np.ndarray  # (sample,) seconds
    y: np.ndarray  # (model, sample, channel) display units
    t_fit: float  # seconds

    def max_error(self, channel: str) -> tuple[float, float]:
        """Largest |proposed - conventional| over [0, T_e] in display units, and its time."""
        k = CHANNELS.index(channel)
        conv, prop = self.y[MODELS.index("conventional"), :, k], self.y[MODELS.index("proposed")]
        diff = np.abs(prop[:, k] - conv)
        window = (self.t <= self.t_fit * (1 + 1e-12)) & np.isfinite(diff)
        if not window.any():
            return float("nan"), float("nan")
        j = int(np.argmax(np.where(window, diff, -np.inf)))
        return float(diff[j]), float(self.t[j])


def in_display_units(ev: Evaluation, k: int, theta: Theta) -> Responses:
    """Point k of an evaluation, converted with the scales of θ."""
    sc = scales(theta)
    factors = np.array(
        [float(s) * DISPLAY[c][1] for s, c in zip(sc.output_scales(), CHANNELS, strict=True)]
    )
    return Responses(
        t=ev.times * float(sc.time),
        y=ev.samples[k] * factors,
        t_fit=float(ev.t_fit[k]) * float(sc.time),
    )


def draw(r: Responses, title: str, note: str) -> Any:
    """Five channels over the test period, and the enlarged displacement panel; the legend
    above the first panel, outside the data (so that it hides no point)."""
    fig = new_figure(7.5, 10.5)
    axes = fig.subplots(6, 1)
    conv, prop = MODELS.index("conventional"), MODELS.index("proposed")
    every = max(1, len(r.t) // 400)
    for ax, c in zip(axes[:5], CHANNELS, strict=True):
        k = CHANNELS.index(c)
        _dots_and_circles(ax, r.t, r.y[conv, :, k], r.y[prop, :, k], every)
        ax.set_ylabel(DISPLAY[c][0])
        ax.axvline(r.t_fit, color="0.6", lw=0.6, ls="--")
    # above the first panel, in the margin that the layout keeps for it
    axes[0].legend(
        loc="lower right",
        bbox_to_anchor=(1.0, 1.0),
        ncols=2,
        frameon=False,
        borderaxespad=0.2,
        markerscale=2,
    )
    err, t_err = r.max_error("s")
    ax = axes[5]
    if np.isfinite(t_err):
        span = max((r.t[-1] - r.t[0]) / 40, 3 * (r.t[1] - r.t[0]))
        window = (r.t >= t_err - span) & (r.t <= t_err + span)
        k = CHANNELS.index("s")
        _dots_and_circles(ax, r.t[window], r.y[conv, window, k], r.y[prop, window, k], 1)
        ax.set_title(
            f"enlarged: displacement around its largest difference, {err:.3g} mm at "
            f"t = {t_err:.4g} s",
            fontsize=8,
        )
    ax.set_ylabel("s [mm]")
    ax.set_xlabel("time t [s]")
    fig.suptitle(f"{title}\n{note}", fontsize=8, **PLAIN)
    return fig


def _dots_and_circles(ax: Any, t: np.ndarray, conv: np.ndarray, prop: np.ndarray, every: int):
    ax.plot(t[::every], conv[::every], ".", ms=2.5, color="C0", label="conventional")
    ax.plot(
        t[::every],
        prop[::every],
        "o",
        ms=4.0,
        mfc="none",
        mec="C3",
        mew=0.6,
        label="proposed",
    )
