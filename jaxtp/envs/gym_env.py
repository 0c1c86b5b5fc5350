"""The plane task as a Gymnasium environment (``pip install -e .[gym]``), numpy in and out.

Importing this module registers ``jaxtp/Plane-v0`` (stationary training targets) and
``jaxtp/PlaneMoving-v0`` (moving ones)::

    import gymnasium as gym
    env = gym.make("jaxtp.envs.gym_env:jaxtp/Plane-v0", render_mode="rgb_array")
    # or: import jaxtp.envs.gym_env; gym.make("jaxtp/Plane-v0")

(Gymnasium >= 1.0 has no plugin entry points; the ``module:id`` form imports the module.)
Dynamics, observation ``[8]`` (``jaxtp.envs.observation``), reward ``-dt * |pos - target|``
and bounds are those of ``jaxtp.envs.gymnax_env`` (``plane.reset`` / ``plane.step`` under
``jax.jit``); it needs Gymnasium only, not gymnax. An episode ends
after ``episode_steps`` steps with ``truncated=True`` (a time limit: the state is not terminal).
Every random draw comes from a JAX key drawn from the environment's seeded ``np_random``, so
``reset(seed=s)`` replays the same episode.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np

from jaxtp.envs import plane
from jaxtp.envs.frame import draw_frame
from jaxtp.envs.observation import OBS_DIM, observation, observation_bounds

ENV_IDS = {"jaxtp/Plane-v0": False, "jaxtp/PlaneMoving-v0": True}


@jax.jit
def _reset(key, env: plane.EnvParams):
    obs, state = plane.reset(key, env)
    return observation(obs, state, env), state


@jax.jit
def _step(key, state, action, env: plane.EnvParams):
    obs, nxt, distance = plane.step(key, state, action, env)
    return observation(obs, nxt, env), nxt, -env.dt * distance


class PlaneEnv(gym.Env):
    """Gymnasium ``Env`` of the plane task; ``env_params`` overrides the task (``plane.EnvParams``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, moving: bool = False, render_mode: str | None = None, env_params: plane.EnvParams | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        params = env_params if env_params is not None else plane.EnvParams()
        self.params = (params.replace(moving_fraction=1.0) if moving else params).validate()
        self.render_mode = render_mode
        low, high = (np.asarray(b, np.float32) for b in observation_bounds(self.params))
        self.observation_space = gym.spaces.Box(low, high, (OBS_DIM,), np.float32)
        u = float(self.params.u_max)
        self.action_space = gym.spaces.Box(-u, u, (2,), np.float32)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / float(self.params.dt)))}
        self._state: plane.EnvState | None = None
        self._key: jax.Array | None = None
        self._trail: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        self._key, k = jax.random.split(self._key)
        obs, state = _reset(k, self.params)
        self._state = state
        self._trail = [np.asarray(state.pos)]
        return np.asarray(obs, np.float32), {}

    @property
    def state(self) -> plane.EnvState:
        """The current ``plane.EnvState`` (true position, velocity, acceleration, target, time)."""
        if self._state is None:
            raise RuntimeError("call reset() first")
        return self._state

    def step(self, action):
        if self._state is None or self._key is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, np.float32)
        if action.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {action.shape}")
        self._key, k = jax.random.split(self._key)
        obs, state, reward = _step(k, self._state, jnp.asarray(action), self.params)
        self._state = state
        self._trail.append(np.asarray(state.pos))
        truncated = int(state.time) >= self.params.episode_steps
        info = {"distance": -float(reward) / float(self.params.dt)}
        return np.asarray(obs, np.float32), float(reward), False, truncated, info

    def render(self):
        if self.render_mode != "rgb_array" or self._state is None:
            return None
        target = np.asarray(plane.target_vector(self._state, self.params))
        return draw_frame(np.asarray(self._state.pos), target, float(self.params.x_max), trail=np.stack(self._trail))


def _register() -> None:
    for env_id, moving in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=f"{__name__}:PlaneEnv",
                kwargs={"moving": moving},
                max_episode_steps=plane.EnvParams().episode_steps,
            )


_register()
