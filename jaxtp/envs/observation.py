"""The observation of the plane task for RL libraries: ``[8] = [x1, x2, v1, v2, p1, p2, w1, w2]``,
the noisy plane observation followed by the target vector at the same step, and its bounds.
Shared by the gymnax and the Gymnasium environments (no dependency on either)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxtp.envs import plane
from jaxtp.envs import targets as tg

OBS_DIM = 8
# Observation bounds widen the state bounds by this many noise stds: the Gaussian observation
# noise is unbounded, and leaving the box has probability below 1e-22 per component.
NOISE_STDS_IN_BOUNDS = 10.0


def observation(obs: jax.Array, state: plane.EnvState, env: plane.EnvParams) -> jax.Array:
    """``[8]``: the plane's observation ``obs [4]`` and the target vector ``[4]`` of ``state``."""
    return jnp.concatenate([obs, plane.target_vector(state, env)])


def observation_bounds(env: plane.EnvParams) -> tuple[jax.Array, jax.Array]:
    """``(low [8], high [8])`` of ``observation`` for training episodes (``plane.reset``)."""
    pos = env.x_max + NOISE_STDS_IN_BOUNDS * env.xi_x
    vel = env.v_max + NOISE_STDS_IN_BOUNDS * env.xi_v
    # Stationary targets lie in ±target_range; moving ones on circles of radius up to
    # max(target_range, 0.1) at speed up to max_target_speed (plus float rounding).
    target_pos = jnp.maximum(env.target_range, tg.MIN_TRAIN_RADIUS) * (1 + 1e-4)
    target_vel = env.max_target_speed * (1 + 1e-4) + 1e-6
    high = jnp.stack([pos, pos, vel, vel, target_pos, target_pos, target_vel, target_vel]).astype(jnp.float32)
    return -high, high
