"""The paper's imagined objective solved with a perfect model: receding-horizon planning on the true dynamics.

At every step ``t`` of an episode the planner minimizes the policy loss of the paper's Algorithm 3
with the transition model replaced by the environment itself::

    min over u_t..u_{t+r-1} in the control box of  sum_{k=1..r} |x_{t+k} - g_{t+k}|^2

(``r = 20``, squared position distance, the target sequence of the episode, the TRUE noise-free
dynamics ``jaxtp.envs.plane.step`` from the TRUE current state, hidden acceleration included),
applies the first action and repeats. The closed-loop J of the episode shows what the method could
reach with a perfect transition model υ (and a policy that solves its own objective exactly).

The planner is projected gradient descent with Nesterov momentum (FISTA, step ``1/L`` with ``L``
the largest Hessian eigenvalue of the unclipped problem), ``n_iter`` iterations per step,
warm-started from the previous plan shifted by one step. The clipped dynamics make the problem
non-convex only where a velocity or position bound is active, so this is an achieved optimum of the
imagined objective, not a certified one. One jitted program: the steps are a ``lax.scan``, the
iterations a ``lax.fori_loop``, the episodes a ``vmap``.

With ``noise=True`` the episode is played with the task's process noise (the planner still sees
the true state and plans noise-free, as a perfect mean model would).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.evaluate import eval_states

HORIZON = 20
N_ITER = 100


def plan_cost(U: jax.Array, state: plane.EnvState, env: plane.EnvParams) -> jax.Array:
    """``sum_k |x_{t+k} - g_{t+k}|^2`` of a plan ``U [r, 2]`` from ``state`` on the noise-free ``env``; ``[]``."""
    key = jax.random.PRNGKey(0)

    def one(st, u):
        _, nxt, _ = plane.step(key, st, u, env)
        # squared distance written out: the gradient of |.| is NaN at 0
        return nxt, jnp.sum((nxt.pos - plane.target_vector(nxt, env)[:2]) ** 2)

    return jax.lax.scan(one, state, U)[1].sum()


def lipschitz(env: plane.EnvParams, horizon: int = HORIZON) -> float:
    """Largest eigenvalue of the plan cost's Hessian at rest (no bound active): the step of FISTA is its inverse."""
    env = env.noise_free()
    state = plane.init_state(jnp.zeros(2), tg.stationary(jnp.zeros(2)))
    H = jax.hessian(plan_cost)(jnp.zeros((horizon, 2)), state, env).reshape(2 * horizon, 2 * horizon)
    return float(np.linalg.eigvalsh(np.asarray(H, np.float64)).max())


def _plan(U0, state, env, step_size, n_iter: int):
    """FISTA on the plan, projected onto the box, with gradient restart; returns the best plan ``[r, 2]``
    among the iterates (the cost of a point outside the box is that of its projection: ``step`` clips)."""
    value_and_grad = jax.value_and_grad(plan_cost)
    u_max = env.u_max

    def body(_, carry):
        U, Y, tk, best, best_J = carry
        J, g = value_and_grad(Y, state, env)
        Yc = jnp.clip(Y, -u_max, u_max)
        better = J < best_J
        best, best_J = jnp.where(better, Yc, best), jnp.where(better, J, best_J)
        U_new = jnp.clip(Y - step_size * g, -u_max, u_max)
        restart = jnp.sum(g * (U_new - U)) > 0  # momentum points uphill: start it again
        tk = jnp.where(restart, 1.0, tk)
        t_new = 0.5 * (1.0 + jnp.sqrt(1.0 + 4.0 * tk**2))
        Y = U_new + ((tk - 1.0) / t_new) * (U_new - U)
        return U_new, Y, t_new, best, best_J

    init = (U0, U0, jnp.ones((), U0.dtype), U0, jnp.asarray(jnp.inf, U0.dtype))
    U, _, _, best, best_J = jax.lax.fori_loop(0, n_iter, body, init)
    return jnp.where(plan_cost(U, state, env) < best_J, U, best)


def _episode(key, state, env_run, env_plan, step_size, horizon: int, n_iter: int):
    def one(carry, k):
        st, U = carry
        U = _plan(U, st, env_plan, step_size, n_iter)
        _, nxt, dist = plane.step(k, st, U[0], env_run)
        return (nxt, jnp.concatenate([U[1:], U[-1:]])), dist

    keys = jax.random.split(key, env_run.episode_steps)
    _, dist = jax.lax.scan(one, (state, jnp.zeros((horizon, 2), jnp.float32)), keys)
    return env_run.dt * dist.sum()


@functools.partial(jax.jit, static_argnames=("horizon", "n_iter", "noise"))
def _run(key, states, env, step_size, horizon: int, n_iter: int, noise: bool):
    env_plan = env.noise_free()
    env_run = env if noise else env_plan
    keys = jax.random.split(key, states.pos.shape[0])
    return jax.vmap(_episode, in_axes=(0, 0, None, None, None, None, None))(
        keys, states, env_run, env_plan, step_size, horizon, n_iter
    )


def receding_horizon_J(
    env_params: plane.EnvParams,
    states: plane.EnvState,
    key=None,
    noise: bool = False,
    horizon: int = HORIZON,
    n_iter: int = N_ITER,
) -> np.ndarray:
    """Closed-loop J ``[N]`` of the perfect-model planner on episodes ``states [N]`` at ``env_params``'s gamma."""
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
    if isinstance(n_iter, bool) or not isinstance(n_iter, int) or n_iter < 1:
        raise ValueError(f"n_iter must be a positive integer, got {n_iter!r}")
    env = env_params.validate()
    step = 1.0 / lipschitz(env, horizon)
    key = jax.random.PRNGKey(0) if key is None else key
    return np.asarray(_run(key, states, env, step, horizon, n_iter, bool(noise)), np.float64)


def receding_horizon_eval(env_params: plane.EnvParams, key=None, noise: bool = False, **kw) -> dict[str, np.ndarray]:
    """The 8-target task: ``{"stationary": J [8], "moving": J [8]}``."""
    return {
        c: receding_horizon_J(env_params, eval_states(c == "moving"), key, noise, **kw)
        for c in ("stationary", "moving")
    }
