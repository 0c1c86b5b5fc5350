"""J against the control rotation gamma (the right-hand graph of the paper's trajectory figure):
both learned models, the LQR and the open-loop lower bound, on stationary and moving targets."""

from __future__ import annotations

import numpy as np

from jaxtp.report import canvas
from jaxtp.report_io import write_csv

CONDITIONS = ("stationary", "moving")


def sweep_mean(sweep: dict) -> dict[str, np.ndarray]:
    """``{"stationary": [G], "moving": [G]}``: mean J over the 8 targets of a ``gamma_sweep``."""
    return {c: np.asarray(sweep[c], np.float64).mean(axis=-1) for c in CONDITIONS}


def write_gamma_csv(path, gammas, curves: dict[str, dict]):
    """``gamma_deg,controller,condition,J_mean,J_target0..7``; ``curves``: label -> sweep."""
    rows = []
    for label, sweep in curves.items():
        for c in CONDITIONS:
            per = np.asarray(sweep[c], np.float64)
            for g, row in zip(np.asarray(gammas, np.float64), per):
                rows.append([float(g), label, c, float(row.mean()), *row.tolist()])
    n = np.asarray(next(iter(curves.values()))["stationary"]).shape[-1]
    return write_csv(path, ["gamma_deg", "controller", "condition", "J_mean", *[f"J_target{i}" for i in range(n)]], rows)


STYLES = {
    "model trained on stationary targets": dict(color=canvas.COLOURS["policy_stationary"], ls="-", marker="o"),
    "model trained on moving targets": dict(color=canvas.COLOURS["policy_moving"], ls="-", marker="s"),
    "LQR": dict(color=canvas.COLOURS["lqr"], ls=":", marker="^"),
    "lower bound (open-loop oracle)": dict(color=canvas.COLOURS["lower_bound"], ls="-.", marker=None),
}


def plot_gamma_sweep(path, gammas, curves: dict[str, dict], fail_gamma: float = 90.0):
    """One panel per target condition; ``curves``: label -> ``gamma_sweep`` output."""
    gammas = np.asarray(gammas, np.float64)
    fig = canvas.new_figure("gamma_sweep")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, c in zip(axes, CONDITIONS):
        for label, sweep in curves.items():
            style = STYLES.get(label, {})
            ax.plot(gammas, sweep_mean(sweep)[c], ms=3.5, lw=1.5, label=label, **style)
        for g in (-fail_gamma, fail_gamma):
            ax.axvline(g, color="0.6", lw=0.8, ls="--")
        ax.set_xticks(np.arange(-180, 181, 45))
        ax.set_xlim(-185, 185)
        ax.set_xlabel(canvas.GAMMA_LABEL)
        ax.set_title(f"{c} targets", fontsize="medium")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel(canvas.J_LABEL + " (mean over 8 targets)")
    axes[0].legend(fontsize="small", loc="upper center")
    fig.suptitle("Evaluation cost J against the control rotation γ (dashed lines: γ = ±90°)")
    return canvas.save_png(fig, path)
