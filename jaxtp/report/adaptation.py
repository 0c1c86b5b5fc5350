"""The report's section "Beyond the paper: online adaptation": the protocol of
``jaxtp.adapt`` (``scripts/adapt.py``) on the stationary run, at several rotations.

Figures: adaptation curves (J per block, mean ± std over seeds, the none / LQR / oracle lines),
J against gamma after adaptation beside the non-adaptive robustness curve, trajectories in the
first and last exposure block, the map estimate's error against steps; a table of
aftereffects and savings. Everything is computed from ``adapt.json``-shaped payloads
(``jaxtp.adapt.experiment.to_json``), one per perturbation.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from jaxtp.report import canvas
from jaxtp.report.tables import write_csv

PHASES = ("baseline", "exposure", "washout", "reexposure")
STYLE = {
    "none": dict(color="tab:gray", ls="--"),
    "oracle": dict(color="tab:green", ls=":"),
    "lqr": dict(color="black", ls=":"),
    "adaptive_lqr": dict(color="tab:purple", ls="-."),
    "map": dict(color="tab:blue", ls="-", marker="o", ms=3),
    "residual": dict(color="tab:orange", ls="-", marker="s", ms=3),
}


@dataclasses.dataclass(frozen=True)
class AdaptationSettings:
    gammas: tuple = (-135.0, -90.0, -45.0, 0.0, 45.0, 90.0, 135.0, 180.0)
    exposure: int = 5
    washout: int = 2
    reexposure: int = 2
    seeds: int = 5
    adapters: tuple = ("map",)
    trajectory_gammas: tuple = (90.0, 135.0, 180.0)


TINY_SETTINGS = AdaptationSettings(gammas=(0.0, 90.0, 135.0, 180.0), exposure=2, washout=1, reexposure=1, seeds=2)


def block_series(payload: dict, agent: str) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Labels, mean J and std over seeds of every block of ``agent``, in schedule order."""
    labels, mean, sd = [], [], []
    for ph in PHASES:
        for b, e in enumerate(payload["agents"][agent][ph]):
            labels.append(f"{ph[0].upper()}{b + 1}")
            mean.append(e["J"])
            sd.append(float(np.std(e["J_seeds"])))
    return labels, np.asarray(mean), np.asarray(sd)


def write_blocks_csv(path, payloads: dict[str, dict]) -> Path:
    """``perturbation,agent,phase,block,J,J_std_seeds,J_target0..7``."""
    rows = []
    for label, pl in payloads.items():
        for agent, entry in pl["agents"].items():
            for ph in PHASES + ("switch",):
                items = [entry[ph]] if ph == "switch" else entry[ph]
                for b, e in enumerate(items):
                    rows.append([label, agent, ph, b + 1, e["J"], float(np.std(e["J_seeds"])), *e["J_per_target"]])
    return write_csv(
        path, ["perturbation", "agent", "phase", "block", "J", "J_std_seeds", *[f"J_target{i}" for i in range(8)]], rows
    )


def _grid(n):
    cols = min(n, 4)
    return (n + cols - 1) // cols, cols


def plot_curves(path, payloads: dict[str, dict]) -> Path:
    """One panel per perturbation: J per block for every agent (band: ± std over seeds)."""
    rows, cols = _grid(len(payloads))
    fig = canvas.figure_of_size(4.0 * cols, 3.2 * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax, (label, pl) in zip(axes, payloads.items()):
        for agent in pl["agents"]:
            labels, m, sd = block_series(pl, agent)
            x = np.arange(len(labels))
            ax.plot(x, m, label=agent, **STYLE.get(agent, {}))
            ax.fill_between(x, m - sd, m + sd, color=STYLE.get(agent, {}).get("color"), alpha=0.15)
        ax.axhline(pl["J0"], color="tab:red", lw=0.8, alpha=0.6)
        ax.set_xticks(np.arange(len(labels)), labels, fontsize=7)
        ax.set_yscale("log")
        ax.set_title(label, fontsize=9)
        ax.set_ylabel("J [units·s]")
    for ax in axes[len(payloads) :]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    fig.suptitle("J per block (B: baseline at γ = 0, E: exposure, W: washout, R: re-exposure); red: J0")
    return canvas.save_png(fig, path)


def plot_after_vs_gamma(path, payloads: dict[float, dict]) -> Path:
    """J in the last exposure block against gamma for every agent; ``none`` is the paper's
    non-adaptive robustness curve on the same episodes."""
    gammas = sorted(payloads)
    fig = canvas.figure_of_size(7.0, 4.2)
    ax = fig.subplots()
    for agent in payloads[gammas[0]]["agents"]:
        J = [payloads[g]["agents"][agent]["exposure"][-1]["J"] for g in gammas]
        first = [payloads[g]["agents"][agent]["exposure"][0]["J"] for g in gammas]
        st = STYLE.get(agent, {})
        ax.plot(gammas, J, label=f"{agent} (last exposure block)", **st)
        if agent in ("map", "residual", "adaptive_lqr"):
            ax.plot(gammas, first, color=st.get("color"), ls=(0, (1, 3)), alpha=0.7, label=f"{agent} (first block)")
    ax.set_yscale("log")
    ax.set_xlabel("rotation γ [deg]")
    ax.set_ylabel("J [units·s]")
    ax.legend(fontsize=7)
    return canvas.save_png(fig, path)


def plot_map_error(path, payloads: dict[str, dict]) -> Path:
    fig = canvas.figure_of_size(7.0, 4.0)
    ax = fig.subplots()
    for label, pl in payloads.items():
        if pl["map_error"]:
            ax.plot(np.arange(1, len(pl["map_error"]) + 1), pl["map_error"], label=label)
    ax.axhline(0.05, color="tab:red", lw=0.8, ls="--", label="5 %")
    ax.axvline(50, color="gray", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("step of the first exposure episode")
    ax.set_ylabel("|Â − M|_F / |M|_F")
    ax.legend(fontsize=7)
    return canvas.save_png(fig, path)


def plot_trajectories(path, panels: dict[str, np.ndarray], targets: np.ndarray) -> Path:
    """``panels``: title -> positions ``[8, T+1, 2]``; ``targets [8, 2]``."""
    rows, cols = _grid(len(panels))
    fig = canvas.figure_of_size(3.2 * cols, 3.2 * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax, (title, pos) in zip(axes, panels.items()):
        for i in range(pos.shape[0]):
            ax.plot(pos[i, :, 0], pos[i, :, 1], lw=0.8)
        ax.scatter(targets[:, 0], targets[:, 1], color="tab:blue", s=12)
        ax.scatter([0], [0], color="tab:red", s=12)
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=8)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    return canvas.save_png(fig, path)


def aftereffects(payload: dict, agent: str) -> dict:
    """``aftereffect``: first washout block J / J0; ``savings``: first exposure J minus the
    first re-exposure J (positive: re-adapting is faster)."""
    e = payload["agents"][agent]
    out = {"first_exposure": e["exposure"][0]["J"], "last_exposure": e["exposure"][-1]["J"]}
    out["aftereffect_ratio"] = e["washout"][0]["J"] / payload["J0"] if e["washout"] else None
    out["savings"] = e["exposure"][0]["J"] - e["reexposure"][0]["J"] if e["reexposure"] else None
    return out
