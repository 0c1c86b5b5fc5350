"""Figure plumbing shared by the report's plots: headless figures of fixed pixel size, the
colours and axis labels (with units) every figure uses.

Figures use matplotlib's object API with the Agg canvas (no pyplot, no global backend), and
are saved without ``bbox_inches="tight"``, so a PNG is exactly ``size_in * DPI`` pixels.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Literal

import numpy as np

DPI = 100

# name -> (width, height) in inches; the PNG is (width * DPI, height * DPI) pixels.
FIGURE_SIZES: dict[str, tuple[float, float]] = {
    "eval_task": (5.0, 5.6),
    "learning_curves": (12.0, 8.0),
    "predictions": (12.0, 9.0),
    "predictions_moving": (12.0, 9.0),
    "trajectories": (14.0, 7.6),
    "gamma_sweep": (12.0, 5.0),
    "lqr_states": (9.0, 8.0),
}
# The animation: (width, height) in inches and its dpi (kept small).
GIF_SIZE = (6.4, 3.4)
GIF_DPI = 72

# Colours: stationary red, moving green (the paper's dotted LQR lines), others by role.
COLOURS = {
    "stationary": "tab:red",
    "moving": "tab:green",
    "lqr": "black",
    "optimum": "tab:purple",  # the open-loop optimum (certified bound, achieved)
    "truth": "tab:green",
    "policy_stationary": "tab:blue",
    "policy_moving": "tab:orange",
}
STATE_NAMES = ("x1", "x2", "v1", "v2")
STATE_LABELS = (
    "position x1 [units]",
    "position x2 [units]",
    "velocity v1 [units/s]",
    "velocity v2 [units/s]",
)
J_LABEL = "J [units · s]"
GAMMA_LABEL = "rotation γ [degrees]"
TIME_LABEL = "time [s]"


def iteration_label(episodes_per_iteration: int) -> str:
    return f"training iteration ({episodes_per_iteration} episodes each)"


def pixel_size(name: str) -> tuple[int, int]:
    """The PNG size ``(width, height)`` in pixels of the named figure."""
    w, h = FIGURE_SIZES[name]
    return int(round(w * DPI)), int(round(h * DPI))


def new_figure(name: str):
    """A headless ``Figure`` of the named size (see ``FIGURE_SIZES``)."""
    return figure_of_size(*FIGURE_SIZES[name])


def figure_of_size(
    width: float, height: float, layout: Literal["constrained", "compressed", "tight"] | None = "constrained"
):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig, path) -> Path:
    """Lay the figure out and write it at ``DPI`` (exact pixel size); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def mean_band(ax, x, y, label: str, color, alpha: float = 0.18, **line):
    """Plot the mean over seeds of ``y [S, N]`` against ``x [N]`` with a min-max band (no band
    when ``S = 1``); ``line``: the mean line's style. NaNs are skipped."""
    y = np.atleast_2d(np.asarray(y, np.float64))
    with warnings.catch_warnings():  # an all-NaN column (a missing number) stays a gap
        warnings.simplefilter("ignore", RuntimeWarning)
        ax.plot(x, np.nanmean(y, 0), color=color, label=label, **line)
        if y.shape[0] > 1:
            ax.fill_between(x, np.nanmin(y, 0), np.nanmax(y, 0), color=color, alpha=alpha, lw=0)
