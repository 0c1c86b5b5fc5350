"""The plane task as a gymnax ``Environment`` (``pip install -e .[rl]``).

It wraps ``jaxtp.envs.plane`` unchanged: ``reset_env`` is ``plane.reset`` (the training
distribution of start states and targets), ``step_env`` is ``plane.step``. What gymnax adds:

* observation ``[8] = [x1, x2, v1, v2, p1, p2, w1, w2]``: the noisy plane observation followed
  by the target vector at the same step (a policy without it could not know where to go);
* reward ``-dt * |pos - target|`` for the step just taken, so an episode's return is ``-J``
  (times ``params.reward_scale``, 1 by default);
* ``done`` after ``episode_steps`` steps, with gymnax's auto-reset in ``Environment.step``.

``PlaneGymnaxParams`` holds a whole ``plane.EnvParams`` (field ``env``), so every field of the
task (noise, kappa, the rotation gamma, ...) is a param that can be traced, vmapped or changed
with ``params.replace(env=params.env.replace(rotation_deg=30.0))``.

gymnax >= 1.0 changed ``step`` to return ``(obs, state, reward, terminated, truncated, info)``;
rejax 0.1.3 expects the 5-tuple of gymnax 0.0.x, so the ``rl`` extra pins ``gymnax<1``.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct
from gymnax.environments import environment, spaces

from jaxtp.envs import plane
from jaxtp.envs.observation import OBS_DIM, observation, observation_bounds


class PlaneGymnaxParams(struct.PyTreeNode):
    """gymnax params: the task's ``plane.EnvParams`` (every field a leaf but ``episode_steps``).

    ``reward_scale`` multiplies the reward (default 1: the return is ``-J``). It is a training
    knob for learners whose hyperparameters assume rewards of order one (SAC's entropy bonus
    against per-step rewards of ``dt * distance`` ~ 0.01); it does not change the task or J."""

    env: plane.EnvParams = plane.EnvParams()
    reward_scale: float = 1.0

    @property
    def max_steps_in_episode(self) -> int:
        """gymnax / rejax read this name; the plane's ``episode_steps`` (static)."""
        return self.env.episode_steps


def moving_params(params: PlaneGymnaxParams | None = None) -> PlaneGymnaxParams:
    """The same task with only moving training targets (``moving_fraction = 1``)."""
    params = params or PlaneGymnaxParams()
    return params.replace(env=params.env.replace(moving_fraction=1.0))


def eval_starts(key: chex.PRNGKey, params: PlaneGymnaxParams, moving: bool) -> tuple[jax.Array, plane.EnvState]:
    """The paper's 8 evaluation episodes as starts: ``(obs [8, 8], states [8])`` (origin, at rest,
    targets at distance 0.7; ``jaxtp.evaluate.eval_states``), to play them through ``step``."""
    from jaxtp.evaluate import N_TARGETS, eval_states

    states = eval_states(moving)
    keys = jax.random.split(key, N_TARGETS)
    obs = jax.vmap(lambda k, st: observation(plane.observe(k, st, params.env), st, params.env))(keys, states)
    return obs, states


class PlaneGymnax(environment.Environment):
    """The 2-D point-mass reaching task; state is ``plane.EnvState``, params ``PlaneGymnaxParams``."""

    def __init__(self, moving: bool = False):
        super().__init__()
        self.moving = bool(moving)

    def __hash__(self):  # jit-static (gymnax's step and reset take ``self`` static)
        return hash((type(self), self.moving))

    def __eq__(self, other):
        return type(other) is type(self) and other.moving == self.moving

    @property
    def default_params(self) -> PlaneGymnaxParams:
        """Table 3's task; ``moving=True`` trains on moving targets only (``moving_fraction=1``)."""
        params = PlaneGymnaxParams()
        return moving_params(params) if self.moving else params

    def reset_env(self, key: chex.PRNGKey, params: PlaneGymnaxParams) -> tuple[jax.Array, plane.EnvState]:
        obs, state = plane.reset(key, params.env)
        return observation(obs, state, params.env), state

    def step_env(self, key: chex.PRNGKey, state: plane.EnvState, action: jax.Array, params: PlaneGymnaxParams):
        """``plane.step`` with the same key; returns ``(obs [8], state, reward [], done [], info)``."""
        obs, nxt, distance = plane.step(key, state, jnp.asarray(action, jnp.float32), params.env)
        reward = -params.reward_scale * params.env.dt * distance
        done = nxt.time >= params.env.episode_steps
        return observation(obs, nxt, params.env), nxt, reward, done, {"distance": distance}

    def is_terminal(self, state: plane.EnvState, params: PlaneGymnaxParams) -> jax.Array:
        return state.time >= params.env.episode_steps

    @property
    def name(self) -> str:
        return "PlaneMoving-v0" if self.moving else "Plane-v0"

    @property
    def num_actions(self) -> int:
        return 2

    def action_space(self, params: PlaneGymnaxParams | None = None) -> spaces.Box:
        """``u [2]`` in ``±u_max`` (``plane.step`` clips to it anyway)."""
        params = params or self.default_params
        return spaces.Box(-params.env.u_max, params.env.u_max, (2,), jnp.float32)

    def observation_space(self, params: PlaneGymnaxParams | None = None) -> spaces.Box:
        """``[8]``: observation ``[x1, x2, v1, v2]`` and target ``[p1, p2, w1, w2]``."""
        low, high = observation_bounds((params or self.default_params).env)
        return spaces.Box(low, high, (OBS_DIM,), jnp.float32)
