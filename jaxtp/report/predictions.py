"""The paper's figure "Auto-regressive transition model predictions": ``ar_horizon`` (100) steps
predicted by a model warmed up on ``warmup_steps`` (30) recorded steps and then fed its own
predictions, given the recorded future actions, over the true states; three panels (early in
training, at the end, at the end with the episode played under gamma = 60 degrees).

The episodes are the 16 evaluation episodes (8 stationary, 8 moving targets) played by the
policy of the same iteration and seed, with the evaluation noise of the training metrics, so the
MSE at gamma = 0 equals the run's ``pred_mse_1step`` / ``pred_mse_ar`` of that iteration and seed.
``ar_prediction`` computes every seed in one program (vmapped over the seed axis); the figure
shows one seed (``ARPrediction.seed``).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np

from jaxtp import algorithms as alg
from jaxtp.config import TrainConfig
from jaxtp.evaluate import evaluation_episodes
from jaxtp.report import canvas
from jaxtp.report.tables import write_csv


@dataclasses.dataclass
class ARPrediction:
    """Per seed (leading ``[S]``) or, from ``seed(i)``, of one seed (no seed axis)."""

    mse_1step: np.ndarray  # [S]
    mse_ar: np.ndarray  # [S]
    warmup: int
    preds: np.ndarray  # [S, horizon, 16, 4]: preds[s, k] predicts obs[s, :, warmup + k]
    obs: np.ndarray  # [S, 16, T+1, 4] the recorded (observed) states

    def seed(self, index: int) -> "ARPrediction":
        """Seed ``index`` alone: ``mse_* []``, ``preds [horizon, 16, 4]``, ``obs [16, T+1, 4]``."""
        return ARPrediction(self.mse_1step[index], self.mse_ar[index], self.warmup, self.preds[index], self.obs[index])


@functools.lru_cache(maxsize=None)
def _ar_program(cfg: TrainConfig):
    def run(params, results):
        episodes = evaluation_episodes(results)
        one, ar, preds = alg.autoregressive_mse(params, cfg, episodes, cfg.warmup_steps, cfg.ar_horizon)
        return one, ar, preds, episodes.obs

    return jax.jit(jax.vmap(run))


def ar_prediction(cfg: TrainConfig, transition_params, results: dict) -> ARPrediction:
    """Auto-regressive predictions of every seed's ``transition_params`` (leaves ``[S, ...]``) on
    that seed's episodes of ``results`` (``{"stationary", "moving"}`` with leaves ``[S, 8, ...]``)."""
    one, ar, preds, obs = jax.device_get(_ar_program(cfg)(transition_params, results))
    return ARPrediction(np.asarray(one), np.asarray(ar), cfg.warmup_steps, np.asarray(preds), np.asarray(obs))


def write_predictions_csv(path, panels: dict[str, dict[str, ARPrediction]], episode: int, dt: float):
    """``regime,panel,step,t_s,<true x1..v2>,<pred x1..v2>`` (pred empty in the warm-up) of
    one-seed predictions (``ARPrediction.seed``)."""
    rows = []
    for regime, by_panel in panels.items():
        for panel, p in by_panel.items():
            horizon = p.preds.shape[0]
            for t in range(p.warmup + horizon):
                true = p.obs[episode, t].tolist()
                k = t - p.warmup
                pred = p.preds[k, episode].tolist() if k >= 0 else [""] * 4
                rows.append([regime, panel, t, t * dt, *true, *pred])
    header = [
        "regime",
        "panel",
        "step",
        "t_s",
        *[f"true_{n}" for n in canvas.STATE_NAMES],
        *[f"pred_{n}" for n in canvas.STATE_NAMES],
    ]
    return write_csv(path, header, rows)


def plot_predictions(
    path, name: str, panels: dict[str, ARPrediction], titles: dict[str, str], episode: int, dt: float, suptitle: str
):
    """Rows = the four state variables, columns = ``panels`` (label -> one seed's prediction)."""
    from matplotlib import cm
    from matplotlib.colors import Normalize

    fig = canvas.new_figure(name)
    cols = list(panels)
    axes = fig.subplots(4, len(cols), sharex=True, squeeze=False)
    for j, label in enumerate(cols):
        p = panels[label]
        horizon = p.preds.shape[0]
        t_true = np.arange(p.warmup + horizon) * dt
        t_pred = (p.warmup + np.arange(horizon)) * dt
        norm = Normalize(0, horizon - 1)
        for i in range(4):
            ax = axes[i, j]
            ax.axvspan(0, (p.warmup - 1) * dt, color="0.92", lw=0)
            ax.plot(
                t_true,
                p.obs[episode, : p.warmup + horizon, i],
                color=canvas.COLOURS["truth"],
                lw=2.2,
                label="true state",
            )
            ax.scatter(
                t_pred,
                p.preds[:, episode, i],
                c=np.arange(horizon),
                cmap="viridis",
                norm=norm,
                s=6,
                zorder=3,
                label="AR prediction (blue → yellow)",
            )
            if i == 0:
                err = np.mean((p.preds[:, episode] - p.obs[episode, p.warmup : p.warmup + horizon]) ** 2)
                ax.set_title(
                    f"{titles[label]}\nAR MSE this episode {err:.3g}, all 16: {p.mse_ar:.3g}", fontsize="medium"
                )
            if j == 0:
                ax.set_ylabel(canvas.STATE_LABELS[i])
            if i == 3:
                ax.set_xlabel(canvas.TIME_LABEL)
            ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize="x-small", loc="best")
    sm = cm.ScalarMappable(norm=Normalize(1, panels[cols[0]].preds.shape[0]), cmap="viridis")
    fig.colorbar(sm, ax=axes[:, -1].tolist(), label="prediction step", shrink=0.6)
    fig.suptitle(suptitle + " (grey: teacher-forced warm-up)", fontsize="medium")
    return canvas.save_png(fig, path)
