"""Closed-loop episodes of any controller in the environment: one ``lax.scan`` over steps."""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp
from flax import struct

from jaxtp.controller import Controller
from jaxtp.envs import plane


class Trajectory(struct.PyTreeNode):
    """One episode (leading batch axes when vmapped). ``T = params.episode_steps``.

    ``obs[t]``, ``target[t]`` are seen at step ``t`` (``t = 0..T``); ``action[t]`` is taken
    there; ``pos[t]`` is the true position (``pos[0]`` the start); ``distance[t]`` is
    ``|pos[t+1] - target_pos[t+1]|``, the summands of J.
    """

    obs: jax.Array  # [T+1, 4]
    target: jax.Array  # [T+1, 4]
    action: jax.Array  # [T, 2]
    pos: jax.Array  # [T+1, 2]
    vel: jax.Array  # [T+1, 2]
    acc: jax.Array  # [T+1, 2]
    distance: jax.Array  # [T]


def rollout(
    key: chex.PRNGKey,
    controller: Controller,
    ctrl_params: Any,
    env_params: plane.EnvParams,
    state: plane.EnvState,
) -> Trajectory:
    """Play ``env_params.episode_steps`` steps from ``state`` with ``controller``.

    Not jitted itself (callers jit with ``controller`` static); vmappable over keys/states."""
    k_obs, k_steps = jax.random.split(key)
    obs0, state = plane.reset_to(k_obs, state, env_params)

    def one_step(carry, k):
        obs, st, ctrl_carry = carry
        k_act, k_env = jax.random.split(k)
        target = plane.target_vector(st, env_params)
        action, ctrl_carry = controller.act(ctrl_params, ctrl_carry, obs, target, k_act)
        nobs, nst, dist = plane.step(k_env, st, action, env_params)
        out = (obs, target, action, st.pos, st.vel, st.acc, dist)
        return (nobs, nst, ctrl_carry), out

    keys = jax.random.split(k_steps, env_params.episode_steps)
    init = (obs0, state, controller.init_carry(ctrl_params))
    (obs_T, state_T, _), (obs, target, action, pos, vel, acc, dist) = jax.lax.scan(one_step, init, keys)

    def append(seq, last):
        return jnp.concatenate([seq, last[None]], 0)

    return Trajectory(
        obs=append(obs, obs_T),
        target=append(target, plane.target_vector(state_T, env_params)),
        action=action,
        pos=append(pos, state_T.pos),
        vel=append(vel, state_T.vel),
        acc=append(acc, state_T.acc),
        distance=dist,
    )


def cost_J(traj: Trajectory, dt) -> jax.Array:
    """``J = dt * sum_{t=1..T} |pos_t - target_t|`` per episode, shape ``traj.distance.shape[:-1]``."""
    return dt * jnp.sum(traj.distance, axis=-1)
