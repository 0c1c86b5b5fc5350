"""An animated GIF of final policies reaching the 8 targets (matplotlib.animation with the
Pillow writer; no ffmpeg). Frames are every ``stride``-th step at a small dpi."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from jaxtp.report import canvas
from jaxtp.report.tables import write_csv

if TYPE_CHECKING:
    from jaxtp.evaluate import EvalResult


def write_animation_csv(path, panels: dict[str, EvalResult], stride: int):
    """``panel,target,frame,step,x1,x2,target_x1,target_x2`` of the animated frames."""
    rows = []
    for label, result in panels.items():
        pos = np.asarray(result.traj.pos, np.float64)
        tgt = np.asarray(result.traj.target, np.float64)
        for f, t in enumerate(range(0, pos.shape[1], stride)):
            for i in range(pos.shape[0]):
                rows.append([label, i, f, t, pos[i, t, 0], pos[i, t, 1], tgt[i, t, 0], tgt[i, t, 1]])
    return write_csv(path, ["panel", "target", "frame", "step", "x1", "x2", "target_x1", "target_x2"], rows)


def save_reaching_gif(path, panels: dict[str, EvalResult], dt: float, stride: int = 4, fps: int = 12) -> Path:
    """One panel per ``EvalResult`` (title -> result): the 8 agents (dots with trails) and their
    targets (x) moving over time. Returns the path of the GIF."""
    from matplotlib.animation import PillowWriter

    # A fixed layout (no constrained layout re-run per frame) and one draw per frame.
    fig = canvas.figure_of_size(*canvas.GIF_SIZE, layout=None)
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.2, top=0.88, wspace=0.35)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    artists = []
    data = []
    for ax, (title, result) in zip(axes, panels.items()):
        pos = np.asarray(result.traj.pos, np.float64)
        tgt = np.asarray(result.traj.target, np.float64)[..., :2]
        data.append((pos, tgt))
        n = pos.shape[0]
        colours = [f"C{i % 10}" for i in range(n)]
        trails = [ax.plot([], [], "-", color=colours[i], lw=1)[0] for i in range(n)]
        agents = ax.scatter(pos[:, 0, 0], pos[:, 0, 1], c=colours, s=14, zorder=3)
        targets = ax.scatter(tgt[:, 0, 0], tgt[:, 0, 1], c=colours, marker="x", s=22, zorder=3)
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize="small")
        ax.set_xlabel("x1 [units]", fontsize="small")
        ax.set_ylabel("x2 [units]", fontsize="small")
        ax.tick_params(labelsize="x-small")
        ax.grid(True, alpha=0.3)
        artists.append((trails, agents, targets))
    clock = fig.text(0.5, 0.01, "", ha="center", fontsize="small")
    steps = data[0][0].shape[1]
    frames = list(range(0, steps, stride))
    if frames[-1] != steps - 1:
        frames.append(steps - 1)

    def draw(t):
        for (pos, tgt), (trails, agents, targets) in zip(data, artists):
            for i, line in enumerate(trails):
                line.set_data(pos[i, : t + 1, 0], pos[i, : t + 1, 1])
            agents.set_offsets(pos[:, t])
            targets.set_offsets(tgt[:, t])
        clock.set_text(f"t = {t * dt:.2f} s (step {t})")

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), canvas.GIF_DPI):
        for t in frames:
            draw(t)
            writer.grab_frame()
    return path
