"""J against the control rotation gamma (the right-hand graph of the paper's trajectory figure):
both learned models, the LQR, the open-loop optimum (certified lower bound and achieved J) and the
perfect-model receding-horizon planner, on stationary and moving targets.

Also the evaluation scripts' ``sweep.png`` and ``sweep.csv``. A curve is a ``gamma_sweep``-shaped
dict ``{"stationary": [G, 8], "moving": [G, 8]}`` on the common grid ``gammas``,
or on its own grid when it carries ``"gammas": [B]`` (the optimum is computed on a coarser one).
A learned model's curve carries every seed, ``{"stationary": [S, G, 8], ..., "seeds": [S]}``: it is
drawn as the mean over seeds with a min-max band, and its CSV rows name the seed.
"""

from __future__ import annotations

import numpy as np

from jaxtp.report import canvas
from jaxtp.report.tables import write_csv

CONDITIONS = ("stationary", "moving")
TITLE = "Evaluation cost J against the control rotation γ"


def sweep_mean(sweep: dict) -> dict[str, np.ndarray]:
    """``{"stationary": [G], "moving": [G]}``: mean J over the 8 targets of a ``gamma_sweep``
    (``[S, G]`` for a per-seed sweep)."""
    return {c: np.asarray(sweep[c], np.float64).mean(axis=-1) for c in CONDITIONS}


def _per_seed(sweep: dict, c: str) -> tuple[list, np.ndarray]:
    """``(seed labels [S], J [S, G, 8])``; a seed-independent curve has the one label ``""``."""
    per = np.asarray(sweep[c], np.float64)
    if "seeds" in sweep:
        return [int(s) for s in sweep["seeds"]], per
    return [""], per[None]


def write_gamma_csv(path, gammas, curves: dict[str, dict]):
    """``gamma_deg,controller,condition,seed,J_mean,J_target0..7``; ``curves``: label -> sweep
    (``seed`` empty for a seed-independent curve)."""
    rows = []
    for label, sweep in curves.items():
        for c in CONDITIONS:
            seeds, per = _per_seed(sweep, c)
            for seed, per_g in zip(seeds, per):
                for g, row in zip(np.asarray(sweep.get("gammas", gammas), np.float64), per_g):
                    rows.append([float(g), label, c, seed, float(row.mean()), *row.tolist()])
    n = np.asarray(next(iter(curves.values()))["stationary"]).shape[-1]
    return write_csv(
        path, ["gamma_deg", "controller", "condition", "seed", "J_mean", *[f"J_target{i}" for i in range(n)]], rows
    )


def write_sweep_csv(path, gammas, sweep: dict):
    """``gamma_deg,J_stationary,J_moving`` (mean J over targets), one row per gamma of one sweep."""
    mean = sweep_mean(sweep)
    rows = zip(np.asarray(gammas, np.float64).tolist(), mean["stationary"].tolist(), mean["moving"].tolist())
    return write_csv(path, ["gamma_deg", "J_stationary", "J_moving"], rows)


OPTIMUM_BOUND = "open-loop optimum ≥ (certified lower bound, noise-free)"
OPTIMUM_ACHIEVED = "open-loop optimum ≤ (achieved, noise-free)"
RECEDING_HORIZON = "receding horizon r = 20, perfect model"

STYLES = {
    "model trained on stationary targets": dict(color=canvas.COLOURS["policy_stationary"], ls="-", marker="o"),
    "model trained on moving targets": dict(color=canvas.COLOURS["policy_moving"], ls="-", marker="s"),
    "LQR": dict(color=canvas.COLOURS["lqr"], ls=":", marker="^"),
    OPTIMUM_BOUND: dict(color=canvas.COLOURS["optimum"], ls="-.", marker=None),
    OPTIMUM_ACHIEVED: dict(color=canvas.COLOURS["optimum"], ls="none", marker="x"),
    RECEDING_HORIZON: dict(color="tab:brown", ls="--", marker="d"),
}


def plot_gamma_sweep(path, gammas, curves: dict[str, dict], title: str = TITLE, fail_gamma: float | None = None):
    """One panel per target condition, one line per label of ``curves`` (label -> sweep; the
    labels of ``STYLES`` keep their style, others take the colour cycle; a per-seed sweep: the mean
    with a min-max band); ``fail_gamma``: dashed lines at +-that angle. Writes a PNG."""
    gammas = np.asarray(gammas, np.float64)
    full_circle = gammas.size > 0 and gammas.min() <= -180 and gammas.max() >= 180
    fig = canvas.new_figure("gamma_sweep")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, c in zip(axes, CONDITIONS):
        for i, (label, sweep) in enumerate(curves.items()):
            style = STYLES.get(label, dict(color=f"C{i % 10}", ls="-", marker="o"))
            x = np.asarray(sweep.get("gammas", gammas), np.float64)  # a curve may carry its own grid
            seeds, per = _per_seed(sweep, c)
            note = f" (mean of {len(seeds)} seeds)" if len(seeds) > 1 else ""
            canvas.mean_band(ax, x, per.mean(-1), label + note, ms=3.5, lw=1.5, **style)
        if fail_gamma is not None:
            for g in (-fail_gamma, fail_gamma):
                ax.axvline(g, color="0.6", lw=0.8, ls="--")
        if full_circle:
            ax.set_xticks(np.arange(-180, 181, 45))
            ax.set_xlim(-185, 185)
        ax.set_xlabel(canvas.GAMMA_LABEL)
        ax.set_title(f"{c} targets", fontsize="medium")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel(canvas.J_LABEL + " (mean over 8 targets)")
    axes[0].legend(fontsize="small", loc="upper center")
    if fail_gamma is not None:
        title += f" (dashed lines: γ = ±{fail_gamma:g}°)"
    fig.suptitle(title)
    return canvas.save_png(fig, path)
