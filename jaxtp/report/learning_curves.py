"""The paper's figure "Model performance improves during learning": the transition model's
prediction MSE (one-step and auto-regressive) and the policy's J on stationary and moving
targets against training iterations, for both training regimes, with the LQR's J (dotted: red
stationary, green moving), the certified lower bound on the open-loop optimum (dash-dotted) and the
perfect-model receding-horizon planner (dashed). Each curve is the mean over the run's seeds with
a min-max band.

``references``: ``{"optimum_lower_bound": {cond: J}, "optimum_achieved": {cond: J},
"receding_horizon": {cond: J}}`` at gamma = 0 (the CSV carries all three; the plot the first and last)."""

from __future__ import annotations

import numpy as np

from jaxtp.report import canvas
from jaxtp.report.tables import write_csv

COLUMNS = ("pred_mse_1step", "pred_mse_ar", "J_stationary", "J_moving", "lqr_J_stationary", "lqr_J_moving")


def curves(rows: list[dict]) -> dict[str, np.ndarray]:
    """One run's metrics rows (every seed: column ``seed``, 0 when absent) as arrays:
    ``"seed" [S]``, ``"iteration" [I]`` and each of ``COLUMNS`` ``[S, I]`` (NaN where a seed lacks
    an iteration or a column)."""
    seeds = sorted({int(r.get("seed", 0)) for r in rows})
    its = sorted({int(r["iteration"]) for r in rows})
    out: dict[str, np.ndarray] = {"seed": np.asarray(seeds, np.int64), "iteration": np.asarray(its, np.int64)}
    for c in COLUMNS:
        out[c] = np.full((len(seeds), len(its)), np.nan)
    for r in rows:
        s, i = seeds.index(int(r.get("seed", 0))), its.index(int(r["iteration"]))
        for c in COLUMNS:
            out[c][s, i] = float(r.get(c, np.nan))
    return out


def write_learning_csv(path, metrics: dict[str, list[dict]], references: dict[str, dict[str, float]]):
    """``regime,seed,iteration,<COLUMNS>,<reference>_<condition>...``: one row per seed and
    iteration (each reference constant over the rows)."""
    ref_cols = [(name, cond) for name in references for cond in ("stationary", "moving")]
    rows = []
    for regime, run_rows in metrics.items():
        c = curves(run_rows)
        for j, seed in enumerate(c["seed"]):
            for k, it in enumerate(c["iteration"]):
                rows.append(
                    [
                        regime,
                        int(seed),
                        int(it),
                        *[c[name][j, k] for name in COLUMNS],
                        *[references[name][cond] for name, cond in ref_cols],
                    ]
                )
    header = ["regime", "seed", "iteration", *COLUMNS, *[f"{name}_{cond}" for name, cond in ref_cols]]
    return write_csv(path, header, rows)


def _seeds_note(c: dict) -> str:
    n = c["seed"].size
    return f" (mean of {n} seeds)" if n > 1 else ""


REGIME_COLOUR = {"stationary": canvas.COLOURS["policy_stationary"], "moving": canvas.COLOURS["policy_moving"]}


def plot_learning_curves(
    path, metrics: dict[str, list[dict]], references: dict[str, dict[str, float]], episodes_per_iteration: int
):
    """Top: one-step and AR prediction MSE of both regimes (log scale). Bottom: J of the model
    trained on stationary (left) and on moving targets (right), evaluated on both target kinds.
    Every curve: the mean over seeds, a band from the seeds' min to max."""
    fig = canvas.new_figure("learning_curves")
    axes = fig.subplots(2, 2)
    xlabel = canvas.iteration_label(episodes_per_iteration)
    for ax, col, title in (
        (axes[0, 0], "pred_mse_1step", "one-step prediction MSE"),
        (axes[0, 1], "pred_mse_ar", "auto-regressive prediction MSE (100 steps)"),
    ):
        for regime, run_rows in metrics.items():
            c = curves(run_rows)
            label = f"trained on {regime} targets{_seeds_note(c)}"
            canvas.mean_band(ax, c["iteration"], c[col], label, REGIME_COLOUR[regime], ls="-", lw=1.5)
        ax.set_yscale("log")
        ax.set_title(title, fontsize="medium")
        ax.set_ylabel("MSE [(state units)²]")
    for ax, regime in zip(axes[1], metrics):
        c = curves(metrics[regime])
        for cond in ("stationary", "moving"):
            colour = canvas.COLOURS[cond]
            label = f"policy, {cond} targets{_seeds_note(c)}"
            canvas.mean_band(ax, c["iteration"], c[f"J_{cond}"], label, colour, ls="-", lw=1.5)
            ax.axhline(float(np.nanmean(c[f"lqr_J_{cond}"])), color=colour, ls=":", lw=1.8, label=f"LQR, {cond}")
            ax.axhline(
                references["optimum_lower_bound"][cond],
                color=colour,
                ls="-.",
                lw=1.0,
                alpha=0.8,
                label=f"optimum ≥ (certified), {cond}",
            )
            ax.axhline(
                references["receding_horizon"][cond],
                color=colour,
                ls="--",
                lw=1.0,
                alpha=0.8,
                label=f"receding horizon, {cond}",
            )
        ax.set_yscale("log")
        ax.set_title(f"policy J, model trained on {regime} targets", fontsize="medium")
        ax.set_ylabel(canvas.J_LABEL)
    for ax in axes.ravel():
        ax.set_xlabel(xlabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="x-small")
    fig.suptitle("Learning curves (evaluation on the 8-target task after every iteration; band: min-max over seeds)")
    return canvas.save_png(fig, path)
