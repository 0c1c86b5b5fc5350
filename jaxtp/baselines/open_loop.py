"""The best J Adam finds for each evaluation episode: its 200 actions optimized directly through
the true, noise-free dynamics (an oracle that knows the environment, the target's whole future and
the rotation gamma). An ACHIEVED J (an upper bound on the open-loop optimum), not a lower bound:
the certified lower bound is ``jaxtp.baselines.optimum`` (a linear program).

Each episode's plan is an unconstrained sequence ``z [T, 2]`` mapped into the control box by
``u = u_max * tanh(z)``; the loss is the episode's J computed by ``jaxtp.rollout`` on the
noise-free environment with ``OpenLoopController`` playing the plan. Adam (optax) runs
``n_steps`` steps in one ``lax.scan``, vmapped over the episodes (and over gamma for a sweep),
all in one jitted program; the best iterate of each episode is kept. The warm start is the LQR
that undoes the rotation (``optimize_eval_task``, ``optimize_sweep``) or given plans (``refine_plans``).

The J-surface is only piecewise smooth: the environment clips position, velocity and
acceleration (zero gradient while a bound is active) and the distance ``|pos - target|`` has a
kink at 0. Gradient descent therefore finds a good local optimum, not a certified global one
(at gamma = 0 it ends ~9 % above the certified bound on stationary targets).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, cast

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxtp.baselines.lqr import LQRController, lqr_action
from jaxtp.envs import plane
from jaxtp.evaluate import N_TARGETS, eval_states
from jaxtp.rollout import Trajectory, cost_J, rollout

DEFAULT_STEPS = 400
DEFAULT_LR = 0.05
WARM_START_SHRINK = 0.99999  # |u| of the warm start, so that arctanh stays finite


@dataclasses.dataclass(frozen=True)
class OpenLoopController:
    """Plays a planned action sequence, ignoring observations: params ``[T, 2]`` (actions in
    the control box), carry = the step counter (the last action repeats past the plan's end)."""

    u_max: float = 1.0

    def init_carry(self, params: Any) -> Any:
        return jnp.zeros((), jnp.int32)

    def act(self, params: Any, carry: Any, obs: jax.Array, target: jax.Array, key: jax.Array) -> tuple[jax.Array, Any]:
        action = params[jnp.minimum(carry, params.shape[0] - 1)]
        return jnp.clip(action, -self.u_max, self.u_max), carry + 1


def plan_actions(z: jax.Array, u_max: float) -> jax.Array:
    """Unconstrained plan ``z [..., T, 2]`` -> actions ``u_max * tanh(z)``, strictly inside the box."""
    return u_max * jnp.tanh(z)


def episode_cost(z: jax.Array, env_params: plane.EnvParams, state: plane.EnvState) -> jax.Array:
    """J of one noise-free episode from ``state`` playing ``plan_actions(z)``; shape ``[]``."""
    env = env_params.noise_free()
    traj = rollout(jax.random.PRNGKey(0), OpenLoopController(env.u_max), plan_actions(z, env.u_max), env, state)
    return cost_J(traj, env.dt)


class OpenLoopResult(struct.PyTreeNode):
    actions: jax.Array  # [..., T, 2] the best plan of each episode (inside +-u_max)
    J: jax.Array  # [...] its noise-free J
    J_curve: jax.Array  # [n_steps, ...] J before each Adam step (the optimization's progress)


@dataclasses.dataclass(frozen=True)
class _DerotatedLQR:
    """The warm start's feedback law: the LQR's action rotated back by ``-gamma`` (an oracle
    that knows gamma), ``u = clip(u_LQR @ R(gamma)^T)``; params ``(K [2, 4], R [2, 2])``."""

    u_max: float = 1.0

    def init_carry(self, params: Any) -> Any:
        return ()

    def act(self, params: Any, carry: Any, obs: jax.Array, target: jax.Array, key: jax.Array) -> tuple[jax.Array, Any]:
        K, R = params
        u = lqr_action(K, obs, target, self.u_max) @ R.T
        return jnp.clip(u, -self.u_max, self.u_max), carry


def lqr_plan(env_params: plane.EnvParams, state: plane.EnvState, K: jax.Array) -> jax.Array:
    """The warm start, as an unconstrained plan ``z [T, 2]``: the actions of the LQR (gain
    ``K``) that knows the rotation and undoes it, played in closed loop on the noise-free task
    from ``state`` (at gamma = 0 exactly the LQR's actions)."""
    env = env_params.noise_free()
    R = plane.rotation_matrix(env.rotation_deg)
    traj = rollout(jax.random.PRNGKey(0), _DerotatedLQR(env.u_max), (K, R), env, state)
    return jnp.arctanh(jnp.clip(traj.action / env.u_max, -WARM_START_SHRINK, WARM_START_SHRINK))


def _optimize_one(env_params: plane.EnvParams, state: plane.EnvState, K, n_steps: int, lr):
    """Adam on one episode's plan from the LQR warm start; ``(best_z [T, 2], best_J [], J_curve [n_steps])``."""
    return _adam(env_params, state, lqr_plan(env_params, state, K), n_steps, lr)


def _adam(env_params: plane.EnvParams, state: plane.EnvState, z0: jax.Array, n_steps: int, lr):
    """Adam on one episode's plan from ``z0 [T, 2]``; returns ``(best_z [T, 2], best_J [], J_curve [n_steps])``."""
    # Adam with a warm-up (the first steps of a warm-started plan must be small) and a cosine decay.
    shape = optax.warmup_cosine_decay_schedule(0.0, 1.0, max(n_steps // 10, 1), n_steps, 0.05)
    tx = optax.chain(optax.scale_by_adam(), optax.scale_by_learning_rate(lambda count: lr * shape(count)))
    loss_and_grad = jax.value_and_grad(episode_cost)

    def step(carry, _):
        z, opt, best_z, best_J = carry
        J, g = loss_and_grad(z, env_params, state)
        g = jnp.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)  # the kink of |.| at 0
        better = J < best_J
        best_z = jnp.where(better, z, best_z)
        best_J = jnp.where(better, J, best_J)
        updates, opt = tx.update(g, opt, z)
        z_next = cast(jax.Array, optax.apply_updates(z, updates))  # (optax types it as any pytree)
        return (z_next, opt, best_z, best_J), J

    init = (z0, tx.init(z0), z0, jnp.asarray(jnp.inf, jnp.float32))
    (z, _, best_z, best_J), curve = jax.lax.scan(step, init, None, length=n_steps)
    J_last = episode_cost(z, env_params, state)  # the final iterate counts too
    better = J_last < best_J
    return jnp.where(better, z, best_z), jnp.where(better, J_last, best_J), curve


def _optimize(env_params, states, K, n_steps, lr):
    z, J, curve = jax.vmap(_optimize_one, in_axes=(None, 0, None, None, None))(env_params, states, K, n_steps, lr)
    return OpenLoopResult(actions=plan_actions(z, env_params.u_max), J=J, J_curve=jnp.swapaxes(curve, 0, 1))


def _gain(env_params: plane.EnvParams) -> jax.Array:
    return LQRController.params(float(env_params.kappa))


def _check(n_steps: int, lr) -> None:
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
    if not float(lr) > 0:
        raise ValueError(f"lr must be a positive number, got {lr!r}")


@functools.partial(jax.jit, static_argnames=("n_steps",))
def _optimize_jit(env_params, states, K, n_steps, lr):
    return _optimize(env_params, states, K, n_steps, lr)


def optimize_episodes(
    env_params: plane.EnvParams, states: plane.EnvState, n_steps: int = DEFAULT_STEPS, lr: float = DEFAULT_LR
) -> OpenLoopResult:
    """Optimize the plans of a batch of episodes ``states [N]`` (noise-free; the rotation is
    ``env_params.rotation_deg``). Returns plans ``[N, T, 2]``, ``J [N]``, ``J_curve [n_steps, N]``."""
    _check(n_steps, lr)
    return _optimize_jit(env_params, states, _gain(env_params), n_steps, lr)


@functools.partial(jax.jit, static_argnames=("n_steps",))
def _refine_jit(env_params, states, plans, n_steps, lr):
    z0 = jnp.arctanh(jnp.clip(plans / env_params.u_max, -WARM_START_SHRINK, WARM_START_SHRINK))
    z, J, curve = jax.vmap(_adam, in_axes=(None, 0, 0, None, None))(env_params, states, z0, n_steps, lr)
    return OpenLoopResult(actions=plan_actions(z, env_params.u_max), J=J, J_curve=jnp.swapaxes(curve, 0, 1))


def refine_plans(
    env_params: plane.EnvParams, states: plane.EnvState, plans: jax.Array, n_steps: int, lr: float
) -> OpenLoopResult:
    """Adam from given plans ``[N, T, 2]`` (inside the box) for episodes ``states [N]``, noise-free."""
    _check(n_steps, lr)
    return _refine_jit(env_params.noise_free(), states, plans, n_steps, lr)


def _both_states() -> plane.EnvState:
    """The 16 evaluation episodes: 8 stationary, then 8 moving."""
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), eval_states(False), eval_states(True))


def _split(result: OpenLoopResult) -> dict[str, OpenLoopResult]:
    n = N_TARGETS

    def pick(sl):
        return OpenLoopResult(
            actions=result.actions[..., sl, :, :], J=result.J[..., sl], J_curve=result.J_curve[..., sl]
        )

    return {"stationary": pick(slice(0, n)), "moving": pick(slice(n, 2 * n))}


@functools.partial(jax.jit, static_argnames=("n_steps",))
def _eval_task_jit(env_params, K, n_steps, lr):
    return _split(_optimize(env_params, _both_states(), K, n_steps, lr))


def optimize_eval_task(env_params: plane.EnvParams, n_steps: int = DEFAULT_STEPS, lr: float = DEFAULT_LR) -> dict:
    """The 8-target task at ``env_params.rotation_deg``: ``{"stationary": OpenLoopResult [8],
    "moving": OpenLoopResult [8]}``; each ``J`` is achieved (an upper bound on that episode's optimum)."""
    _check(n_steps, lr)
    return _eval_task_jit(env_params, _gain(env_params), n_steps, lr)


@functools.partial(jax.jit, static_argnames=("n_steps",))
def _sweep_jit(env_params, gammas, K, n_steps, lr):
    def at(gamma):
        res = _split(_optimize(env_params.replace(rotation_deg=gamma), _both_states(), K, n_steps, lr))
        return {k: v.J for k, v in res.items()}

    return jax.vmap(at)(gammas)


def optimize_sweep(
    env_params: plane.EnvParams, gammas_deg, n_steps: int = DEFAULT_STEPS, lr: float = DEFAULT_LR
) -> dict[str, jax.Array]:
    """J per target of plans optimized separately at every rotation in ``gammas_deg [G]``
    (one program, vmapped over gamma): ``{"stationary": [G, 8], "moving": [G, 8]}``, the same
    layout as ``jaxtp.evaluate.gamma_sweep``."""
    _check(n_steps, lr)
    return _sweep_jit(env_params, jnp.asarray(gammas_deg, jnp.float32), _gain(env_params), n_steps, lr)


def play_plans(key: chex.PRNGKey, plans: jax.Array, env_params: plane.EnvParams, moving: bool) -> Trajectory:
    """Play plans ``[8, T, 2]`` on the 8 evaluation episodes with ``rollout`` (the environment
    as given, noise included if it has any); a ``Trajectory`` with leading axis 8."""
    states = eval_states(moving)
    keys = jax.random.split(key, N_TARGETS)
    ctrl = OpenLoopController(env_params.u_max)
    return jax.vmap(rollout, in_axes=(0, None, 0, None, 0))(keys, ctrl, plans, env_params, states)
