"""Where the open-loop optimum of J lies: a certified lower bound and the best achieved episode.

For each episode (the 8-target evaluation task, or any start states):

* ``lower_bound = min(LP bound, wall bound)``: ``jaxtp.baselines.lp_bound`` bounds every episode in
  which the position clip is never active (class A), ``jaxtp.baselines.wall_bound`` every other one
  (class B). Both are certified (weak duality; elementary inequalities), so the optimum is ``>=`` it.
* ``achieved``: J of an action sequence replayed through the environment's own ``step`` (noise-free,
  float32): the LP solution's controls, or those refined by the Adam optimizer of
  ``jaxtp.baselines.open_loop`` warm-started from them, whichever is lower. So the optimum is ``<=`` it.

**Assumptions.** None beyond the model: the bound holds for the exact-arithmetic dynamics of
``jaxtp.envs.plane`` (noise-free, targets as the environment computes them). The environment itself
runs in float32, so a replayed J can differ from the exact-arithmetic J of the same actions by
~1e-6 relative. The LP's value is recomputed by weak duality from HiGHS's duals, so it does not
rely on the solver's tolerances. **Checks.** ``realizable``: every effective acceleration of the LP
solution is produced by a control (exactly, up to 1e-9), which proves the LP solution is an episode
of the true dynamics; then ``lp_cost`` is its exact J and the relaxation was tight. ``wall_bound >
lp_bound`` shows that touching the wall cannot help (the bound is then the LP's).
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxtp.baselines import accel_set, lp_bound, open_loop, wall_bound
from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.evaluate import eval_states
from jaxtp.rollout import cost_J, rollout

REALIZABLE_TOL = 1e-9
REFINE_STEPS = 100
REFINE_LR = 0.002


@dataclasses.dataclass
class EpisodeBounds:
    """Per-episode arrays ``[N]`` (plans ``[N, T, 2]``)."""

    lower_bound: np.ndarray  # certified: min(lp_bound, wall_bound)
    achieved: np.ndarray  # replayed J of the best plan
    lp_bound: np.ndarray
    wall_bound: np.ndarray
    lp_cost: np.ndarray  # exact-arithmetic J of the LP solution
    lp_replay: np.ndarray  # float32 replay of the LP solution's controls
    refined: np.ndarray  # replayed J of the Adam refinement (inf if not run)
    realizable: np.ndarray  # bool
    plans: np.ndarray
    lp_rounds: np.ndarray
    solve_s: float  # wall time of the LPs

    @property
    def gap(self) -> np.ndarray:
        """``achieved / lower_bound - 1`` per episode."""
        return self.achieved / self.lower_bound - 1.0


def dynamics(env_params: plane.EnvParams) -> lp_bound.Dynamics:
    p = env_params
    return lp_bound.Dynamics(
        dt=float(p.dt), x_max=float(p.x_max), v_max=float(p.v_max), a_max=float(p.a_max), u_max=float(p.u_max)
    )


@functools.partial(jax.jit, static_argnames=("T",))
def _targets(motion: tg.TargetMotion, dt, T: int) -> jax.Array:
    """Target positions ``g_1..g_T`` of every episode, ``[N, T, 2]``, exactly as the environment computes them."""
    at = lambda m: jax.vmap(lambda t: tg.target_at(m, t, dt)[:2])(jnp.arange(1, T + 1))  # noqa: E731
    return jax.vmap(at)(motion)


@jax.jit
def replay(env_params: plane.EnvParams, states: plane.EnvState, plans: jax.Array) -> jax.Array:
    """J of plans ``[N, T, 2]`` from ``states [N]`` through ``rollout`` on the noise-free task; ``[N]``."""
    env = env_params.noise_free()
    ctrl = open_loop.OpenLoopController(env.u_max)
    traj = jax.vmap(rollout, in_axes=(None, None, 0, None, 0))(jax.random.PRNGKey(0), ctrl, plans, env, states)
    return cost_J(traj, env.dt)


def solve_states(
    env_params: plane.EnvParams,
    states: plane.EnvState,
    refine_steps: int = REFINE_STEPS,
    rel_tol: float = lp_bound.REL_TOL,
) -> EpisodeBounds:
    """Bounds and achieved J for every episode of ``states [N]`` at ``env_params.rotation_deg``."""
    env = env_params.noise_free().validate()
    dyn, M, T = dynamics(env), accel_set.control_matrix(env), env.episode_steps
    x0, v0, a0 = (np.asarray(z, np.float64) for z in (states.pos, states.vel, states.acc))
    if np.any(np.asarray(states.time) != 0):
        raise ValueError("episodes must start at step 0")
    g = np.asarray(_targets(states.target, env.dt, T), np.float64)
    x1 = np.clip(x0 + dyn.dt * v0, -dyn.x_max, dyn.x_max)
    v1 = np.clip(v0 + dyn.dt * a0, -dyn.v_max, dyn.v_max)
    t0 = time.time()
    sols = [lp_bound.solve_episode(dyn, M, x1[n], v1[n], g[n], rel_tol=rel_tol) for n in range(g.shape[0])]
    walls = np.array(
        [
            wall_bound.wall_touch_bound(x0[n], v0[n], a0[n], g[n], dyn.dt, dyn.x_max, dyn.v_max, dyn.a_max)[0]
            for n in range(g.shape[0])
        ]
    )
    solve_s = time.time() - t0
    plans = np.stack([s.u for s in sols]).astype(np.float32)
    lp_replay = np.asarray(replay(env, states, jnp.asarray(plans)), np.float64)
    refined = np.full_like(lp_replay, np.inf)
    best = plans
    if refine_steps > 0:
        res = jax.device_get(open_loop.refine_plans(env, states, jnp.asarray(plans), refine_steps, REFINE_LR))
        refined = np.asarray(replay(env, states, jnp.asarray(res.actions)), np.float64)
        best = np.where((refined < lp_replay)[:, None, None], np.asarray(res.actions), plans)
    lp_b = np.array([s.bound for s in sols])
    return EpisodeBounds(
        lower_bound=np.minimum(lp_b, walls),
        achieved=np.minimum(lp_replay, refined),
        lp_bound=lp_b,
        wall_bound=walls,
        lp_cost=np.array([s.cost for s in sols]),
        lp_replay=lp_replay,
        refined=refined,
        realizable=np.array([s.violation <= REALIZABLE_TOL for s in sols]),
        plans=best,
        lp_rounds=np.array([s.rounds for s in sols]),
        solve_s=solve_s,
    )


def solve_eval_task(env_params: plane.EnvParams, refine_steps: int = REFINE_STEPS) -> dict[str, EpisodeBounds]:
    """The 8-target task at ``env_params.rotation_deg``: ``{"stationary": EpisodeBounds, "moving": ...}``."""
    return {c: solve_states(env_params, eval_states(c == "moving"), refine_steps) for c in ("stationary", "moving")}


ANGLES_DEG = tuple(float(a) for a in np.asarray(tg.eval_angles_deg()))  # the 8 targets' angles


def condition_json(b: EpisodeBounds) -> dict:
    """One condition for ``scripts/bound.py --json``: means over the 8 targets, per-target pairs, the checks."""
    lb, ach = float(np.mean(b.lower_bound)), float(np.mean(b.achieved))
    return {
        "lower_bound": lb,
        "achieved": ach,
        "per_target": [[float(x), float(y)] for x, y in zip(b.lower_bound, b.achieved)],
        "gap_pct": 100.0 * (ach / lb - 1.0),
        "checks": {
            "realizable": int(np.sum(b.realizable)),
            "wall_above_lp": int(np.sum(b.wall_bound > b.lp_bound)),
            "lp_cost": float(np.mean(b.lp_cost)),
            "lp_replay": float(np.mean(b.lp_replay)),
            "adam_refined": float(np.mean(b.refined)) if np.all(np.isfinite(b.refined)) else None,
            "max_lp_rounds": int(np.max(b.lp_rounds)),
        },
        "solve_s": b.solve_s,
    }
