"""Episodes that start from and return a controller carry, and blocks of them.

``episode`` is ``jaxtp.rollout.rollout`` with the controller's carry passed in and out (so an
adapter's state runs on) and an optional switch of the task mid-episode: steps ``t >=
switch_step`` use ``env_after``. ``block`` plays the 8-target task's episodes one after the
other (a ``lax.scan``), the carry running on from one episode to the next (the controller's
``new_episode`` clears its per-episode memory in between).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxtp import evaluate as ev
from jaxtp.adapt.estimator import relative_error
from jaxtp.envs import plane


class EpisodeOut(struct.PyTreeNode):
    J: jax.Array  # []
    pos: jax.Array  # [T+1, 2] true positions
    map_error: jax.Array  # [T] relative Frobenius error of the controller's A_hat after each step


def _select(flag, a, b):
    return jax.tree.map(lambda x, y: jnp.where(flag, y, x), a, b)


def episode(
    key,
    controller,
    params,
    env_before: plane.EnvParams,
    env_after: plane.EnvParams,
    switch_step,
    state: plane.EnvState,
    carry,
):
    """One episode from ``state`` with ``carry``; returns ``(EpisodeOut, carry)``. The map error
    compares the estimate with the map of the step's own task (``R(gamma) @ action_map``)."""
    k_obs, k_steps = jax.random.split(key)
    obs0, state = plane.reset_to(k_obs, state, env_before)
    M0, M1 = plane.control_map(env_before), plane.control_map(env_after)

    def one_step(c, k):
        obs, st, cc = c
        k_act, k_env = jax.random.split(k)
        after = st.time >= switch_step
        env = _select(after, env_before, env_after)
        target = plane.target_vector(st, env)
        M = jnp.where(after, M1, M0)
        p = {**params, "map": M} if isinstance(params, dict) else params  # what an oracle knows
        action, cc = controller.act(p, cc, obs, target, k_act)
        nobs, nst, dist = plane.step(k_env, st, action, env)
        err = relative_error(controller.estimate(p, cc), M)
        return (nobs, nst, cc), (st.pos, dist, err)

    keys = jax.random.split(k_steps, env_before.episode_steps)
    (_, state_T, carry), (pos, dist, err) = jax.lax.scan(one_step, (obs0, state, carry), keys)
    pos = jnp.concatenate([pos, state_T.pos[None]], 0)
    return EpisodeOut(J=env_before.dt * dist.sum(), pos=pos, map_error=err), carry


def block(key, controller, params, env: plane.EnvParams, carry, moving: bool = False):
    """The 8 evaluation episodes in sequence: ``(EpisodeOut with leading [8], carry)``."""
    states = ev.eval_states(moving)
    keys = jax.random.split(key, ev.N_TARGETS)

    def one(cc, xs):
        k, st = xs
        cc = controller.new_episode(params, cc)
        out, cc = episode(k, controller, params, env, env, 0, st, cc)
        return cc, out

    carry, outs = jax.lax.scan(one, carry, (keys, states))
    return outs, carry


def switch_case(
    key, controller, params, env0: plane.EnvParams, env1: plane.EnvParams, switch_step, carry, moving: bool = False
):
    """The 8 episodes side by side (vmapped), each from ``carry``, the task switching from
    ``env0`` to ``env1`` at ``switch_step``: ``EpisodeOut`` with leading ``[8]``."""
    states = ev.eval_states(moving)
    keys = jax.random.split(key, ev.N_TARGETS)

    def one(k, st):
        cc = controller.new_episode(params, carry)
        return episode(k, controller, params, env0, env1, switch_step, st, cc)[0]

    return jax.vmap(one)(keys, states)
