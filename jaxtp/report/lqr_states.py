"""The appendix figure "State dynamics under LQR control": the noise-free LQR from
``[-0.5, 0.5, 0, 0]`` to a stationary target at ``[0.5, -0.5]``, its state evolution and its
overshoot.

Overshoot of axis ``i`` (start ``s_i``, target ``g_i``): how far the position goes past the
target, ``max_t sign(g_i - s_i) * (x_{i,t} - g_i)`` (0 if it never passes it), in units and in
percent of the distance ``|g_i - s_i|``; the reported overshoot is the larger of the two axes.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxtp.baselines.lqr import LQRController
from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.report import canvas
from jaxtp.report.tables import write_csv
from jaxtp.rollout import cost_J, rollout

START = (-0.5, 0.5)
GOAL = (0.5, -0.5)


@dataclasses.dataclass
class LQRStates:
    dt: float
    pos: np.ndarray  # [T+1, 2]
    vel: np.ndarray  # [T+1, 2]
    action: np.ndarray  # [T, 2]
    J: float
    overshoot: float  # units, max over axes
    overshoot_pct: float  # percent of the distance travelled along that axis
    overshoot_axis: int
    final_distance: float  # |pos_T - goal|
    v_max: float

    @property
    def peak_speed(self) -> float:
        """The largest velocity component reached (``v_max`` when it saturates)."""
        return float(np.max(np.abs(self.vel)))

    def to_json(self) -> dict:
        return {
            "start": list(START),
            "goal": list(GOAL),
            "J": self.J,
            "overshoot": self.overshoot,
            "overshoot_pct": self.overshoot_pct,
            "overshoot_axis": f"x{self.overshoot_axis + 1}",
            "final_distance": self.final_distance,
            "peak_speed": self.peak_speed,
        }


def overshoot(pos: np.ndarray, start, goal) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis overshoot ``([2] units, [2] percent)`` of positions ``pos [T+1, 2]``."""
    start, goal = np.asarray(start, np.float64), np.asarray(goal, np.float64)
    direction = np.sign(goal - start)
    past = np.max(direction * (np.asarray(pos, np.float64) - goal), axis=0)
    units = np.maximum(past, 0.0) * (direction != 0)
    return units, 100.0 * units / np.maximum(np.abs(goal - start), 1e-12)


def lqr_state_evolution(env_params: plane.EnvParams) -> LQRStates:
    """Play the noise-free LQR of ``env_params`` (gamma 0) from START to GOAL."""
    env = env_params.noise_free().replace(rotation_deg=0.0)
    state = plane.init_state(jnp.asarray(START), tg.stationary(jnp.asarray(GOAL)))
    K = LQRController.params(float(env.kappa))
    traj = jax.device_get(
        jax.jit(rollout, static_argnums=1)(jax.random.PRNGKey(0), LQRController(float(env.u_max)), K, env, state)
    )
    units, pct = overshoot(traj.pos, START, GOAL)
    axis = int(np.argmax(units))
    return LQRStates(
        dt=float(env.dt),
        pos=np.asarray(traj.pos),
        vel=np.asarray(traj.vel),
        action=np.asarray(traj.action),
        J=float(cost_J(traj, env.dt)),
        overshoot=float(units[axis]),
        overshoot_pct=float(pct[axis]),
        overshoot_axis=axis,
        final_distance=float(np.linalg.norm(traj.pos[-1] - np.asarray(GOAL))),
        v_max=float(env.v_max),
    )


def write_lqr_csv(path, s: LQRStates):
    T = s.action.shape[0]
    rows = []
    for t in range(T + 1):
        u = s.action[t].tolist() if t < T else ["", ""]
        rows.append([t, t * s.dt, *s.pos[t].tolist(), *s.vel[t].tolist(), *u])
    return write_csv(path, ["step", "t_s", "x1", "x2", "v1", "v2", "u1", "u2"], rows)


def plot_lqr_states(path, s: LQRStates, v_max: float, u_max: float):
    fig = canvas.new_figure("lqr_states")
    ax_p, ax_v, ax_u = fig.subplots(3, 1, sharex=True)
    t = np.arange(s.pos.shape[0]) * s.dt
    for i, colour in ((0, "tab:blue"), (1, "tab:orange")):
        ax_p.plot(t, s.pos[:, i], color=colour, label=f"x{i + 1}")
        ax_p.axhline(GOAL[i], color=colour, ls="--", lw=1, label=f"target x{i + 1} = {GOAL[i]:g}")
        ax_v.plot(t, s.vel[:, i], color=colour, label=f"v{i + 1}")
        ax_u.step(t[:-1], s.action[:, i], where="post", color=colour, label=f"u{i + 1}")
    for ax, bound, name in ((ax_v, v_max, "±v_max"), (ax_u, u_max, "±u_max")):
        ax.axhline(bound, color="0.5", ls=":", lw=1, label=name)
        ax.axhline(-bound, color="0.5", ls=":", lw=1)
    i = s.overshoot_axis
    k = int(np.argmax(np.sign(GOAL[i] - START[i]) * (s.pos[:, i] - GOAL[i])))
    ax_p.annotate(
        f"overshoot {s.overshoot:.4f} units ({s.overshoot_pct:.2f}% of the distance)",
        xy=(t[k], s.pos[k, i]),
        xytext=(0.45, 0.62),
        textcoords="axes fraction",
        fontsize="small",
        arrowprops=dict(arrowstyle="->", lw=0.8),
    )
    ax_p.set_ylabel("position [units]")
    ax_v.set_ylabel("velocity [units/s]")
    ax_u.set_ylabel("control u [1]")
    ax_u.set_xlabel(canvas.TIME_LABEL)
    for ax in (ax_p, ax_v, ax_u):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small", loc="right", ncol=2)
    fig.suptitle(
        f"LQR from [{START[0]:g}, {START[1]:g}, 0, 0] to [{GOAL[0]:g}, {GOAL[1]:g}, 0, 0] (noise-free)\n"
        f"overshoot {s.overshoot_pct:.2f}% ({s.overshoot:.2g} units), J = {s.J:.3f} units·s"
    )
    return canvas.save_png(fig, path)
