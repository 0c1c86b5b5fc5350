"""Trajectory figures of the 8-target task: the task layout (the paper's "Eight equidistant
targets" figure), the A-H grid of "Example trajectory plots" (rows: stationary and moving
targets; columns: early policy, final policy, LQR, LQR under gamma = 60 degrees) and the
evaluation scripts' one-row ``trajectories.png``."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxtp.envs import targets as tg
from jaxtp.report import canvas
from jaxtp.report.tables import write_csv

if TYPE_CHECKING:
    from jaxtp.evaluate import EvalResult


@dataclasses.dataclass
class Panel:
    letter: str  # "A" .. "H"
    title: str
    condition: str  # "stationary" | "moving"
    result: EvalResult  # numpy leaves


def _draw_episodes(ax, result, limit: float):
    pos = np.asarray(result.traj.pos, np.float64)  # [8, T+1, 2]
    target = np.asarray(result.traj.target, np.float64)[..., :2]
    for i in range(pos.shape[0]):
        colour = f"C{i % 10}"
        ax.plot(target[i, :, 0], target[i, :, 1], ":", color=colour, lw=1)
        ax.plot(target[i, -1, 0], target[i, -1, 1], "x", color=colour, ms=5)
        ax.plot(pos[i, :, 0], pos[i, :, 1], "-", color=colour, lw=1.1)
    ax.plot(0.0, 0.0, "o", color="tab:red", ms=4)
    ax.set_xlim(-limit, limit)
    ax.set_ylim(-limit, limit)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)


def plot_trajectory_grid(path, rows: list[tuple[str, list[Panel]]], limit: float = 1.0, suptitle: str = ""):
    """``rows``: ``(row label, panels)``; every panel's 8 episodes (solid), the targets' paths
    (dotted) and final positions (x), start (red dot), with its J in the title."""
    fig = canvas.new_figure("trajectories")
    n_cols = max(len(p) for _, p in rows)
    axes = fig.subplots(len(rows), n_cols, squeeze=False)
    for r, (row_label, panels) in enumerate(rows):
        for c, panel in enumerate(panels):
            ax = axes[r, c]
            _draw_episodes(ax, panel.result, limit)
            J = float(np.mean(np.asarray(panel.result.J_per_target)))
            ax.set_title(f"{panel.letter}: {panel.title}\nJ = {J:.3f} units·s", fontsize="medium", loc="left")
            ax.set_xlabel("x1 [units]")
            if c == 0:
                ax.set_ylabel(f"{row_label}\nx2 [units]")
    handles = [
        axes[0, 0].plot([], [], "-", color="0.3", label="agent position")[0],
        axes[0, 0].plot([], [], ":", color="0.3", label="target path")[0],
        axes[0, 0].plot([], [], "x", color="0.3", label="target at the end")[0],
        axes[0, 0].plot([], [], "o", color="tab:red", label="start")[0],
    ]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize="small")
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    engine = fig.get_layout_engine()
    if isinstance(engine, ConstrainedLayoutEngine):  # (canvas figures use the constrained layout)
        engine.set(rect=(0, 0.05, 1, 0.95))
    if suptitle:
        fig.suptitle(suptitle)
    return canvas.save_png(fig, path)


def plot_trajectories(path, results: Mapping[str, EvalResult], title: str | None = None, limit: float = 1.0):
    """One panel per ``EvalResult`` in ``results`` (label -> result): the true positions of
    every episode (solid), the target's path (dotted) and its final position (x). PNG."""
    n = max(len(results), 1)
    fig = canvas.figure_of_size(4.2 * n, 4.4)
    for k, (label, result) in enumerate(results.items()):
        ax = fig.add_subplot(1, n, k + 1)
        _draw_episodes(ax, result, limit)
        J = float(np.mean(np.asarray(result.J_per_target)))
        ax.set_title(f"{label}: J = {J:.3f}", fontsize="medium")
        ax.set_xlabel("x1 [units]")
        if k == 0:
            ax.set_ylabel("x2 [units]")
    if title:
        fig.suptitle(title)
    return canvas.save_png(fig, path)


def write_trajectories_csv(path, rows: list[tuple[str, list[Panel]]]):
    """``panel,title,condition,target,step,x1,x2,target_x1,target_x2`` for every episode step."""
    out = []
    for _, panels in rows:
        for panel in panels:
            pos = np.asarray(panel.result.traj.pos, np.float64)
            target = np.asarray(panel.result.traj.target, np.float64)
            for i in range(pos.shape[0]):
                for t in range(pos.shape[1]):
                    out.append(
                        [
                            panel.letter,
                            panel.title,
                            panel.condition,
                            i,
                            t,
                            pos[i, t, 0],
                            pos[i, t, 1],
                            target[i, t, 0],
                            target[i, t, 1],
                        ]
                    )
    return write_csv(path, ["panel", "title", "condition", "target", "step", "x1", "x2", "target_x1", "target_x2"], out)


def plot_eval_task(path, dt: float, steps: int):
    """The 8 targets (blue) at distance 0.7 around the start (red); the moving targets' circle
    and direction (clockwise, speed 0.5) dashed."""
    fig = canvas.new_figure("eval_task")
    ax = fig.add_subplot(1, 1, 1)
    still = tg.target_at(tg.eval_targets(False), 0, dt)
    moving = tg.eval_targets(True)
    theta = np.linspace(0, 2 * np.pi, 200)
    ax.plot(
        tg.EVAL_RADIUS * np.cos(theta),
        tg.EVAL_RADIUS * np.sin(theta),
        "--",
        color="0.6",
        lw=1,
        label=f"moving targets' path; arrows: initial\nvelocity (clockwise, {tg.EVAL_SPEED:g} units/s)",
    )
    p0 = np.asarray(still)[:, :2]
    v0 = np.asarray(tg.target_at(moving, 0, dt))[:, 2:]  # initial velocities (clockwise tangents)
    for i in range(p0.shape[0]):
        ax.annotate("", xy=p0[i] + 0.4 * v0[i], xytext=p0[i], arrowprops=dict(arrowstyle="->", color="0.4", lw=1.0))
    ax.plot(p0[:, 0], p0[:, 1], "o", color="tab:blue", ms=9, label="targets (start positions)")
    for i, (x, y) in enumerate(p0):
        ax.text(x * 1.2, y * 1.2, f"{i}", ha="center", va="center", fontsize="small")
    ax.plot(0, 0, "o", color="tab:red", ms=9, label="start [0, 0]")
    ax.set_xlim(-1, 1)
    ax.set_ylim(-1, 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x1 [units]")
    ax.set_ylabel("x2 [units]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="x-small", loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    ax.set_title(f"8-target task: distance {tg.EVAL_RADIUS:g}, {steps} steps of {dt:g} s", fontsize="medium")
    return canvas.save_png(fig, path)


def write_eval_task_csv(path, dt: float, steps: int):
    rows = []
    for moving in (False, True):
        motion = tg.eval_targets(moving)
        tv = np.asarray(jax.vmap(lambda t: tg.target_at(motion, t, dt))(jnp.arange(steps + 1)))  # [T+1, 8, 4]
        for t in range(tv.shape[0]):
            for i in range(tv.shape[1]):
                rows.append(["moving" if moving else "stationary", i, t, *tv[t, i].tolist()])
    return write_csv(path, ["condition", "target", "step", "p1", "p2", "w1", "w2"], rows)
