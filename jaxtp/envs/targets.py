"""Targets on circles: stationary (radius 0) or moving at constant angular velocity.

A target's position at step ``t`` is ``center + radius * [cos th, sin th]`` with
``th = phase + omega * t * dt``; its velocity is the exact time derivative. ``omega < 0`` is
clockwise. Evaluation moving targets (paper, Results): radius 0.7 about the origin, speed 0.5,
clockwise, so ``omega = -0.5 / 0.7`` rad/s.

Training distribution (``sample_target``), documented because the paper leaves it open:
  * stationary (probability ``1 - moving_fraction``): position uniform in ``±target_range``²;
  * moving (probability ``moving_fraction``): a circle about the origin with radius uniform in
    ``[0.1, target_range]``, phase uniform in ``[0, 2 pi)``, direction clockwise or
    counter-clockwise with equal probability, and speed uniform in ``[0, max_target_speed]``.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

EVAL_RADIUS = 0.7
EVAL_SPEED = 0.5
MIN_TRAIN_RADIUS = 0.1


class TargetMotion(struct.PyTreeNode):
    """Circular target motion; every field may carry leading batch axes."""

    center: jax.Array  # [2]
    radius: jax.Array  # []
    phase: jax.Array  # [] rad at step 0
    omega: jax.Array  # [] rad/s, negative = clockwise


def stationary(position) -> TargetMotion:
    """A target fixed at ``position [2]``."""
    position = jnp.asarray(position, jnp.float32)
    zero = jnp.zeros(position.shape[:-1], jnp.float32)
    return TargetMotion(center=position, radius=zero, phase=zero, omega=zero)


def circular(radius, phase, speed, clockwise: bool | jax.Array = True, center=(0.0, 0.0)) -> TargetMotion:
    """A target on a circle about ``center`` at linear ``speed`` (units/s)."""
    radius = jnp.asarray(radius, jnp.float32)
    direction = jnp.where(jnp.asarray(clockwise), -1.0, 1.0)
    omega = direction * jnp.asarray(speed, jnp.float32) / radius
    center = jnp.broadcast_to(jnp.asarray(center, jnp.float32), radius.shape + (2,))
    phase = jnp.broadcast_to(jnp.asarray(phase, jnp.float32), radius.shape)
    return TargetMotion(center=center, radius=radius, phase=phase, omega=omega)


def target_at(motion: TargetMotion, t, dt) -> jax.Array:
    """Target vector ``[p1, p2, w1, w2]`` at step ``t`` (int), shape ``[4]``."""
    theta = motion.phase + motion.omega * jnp.asarray(t, jnp.float32) * dt
    direction = jnp.stack([jnp.cos(theta), jnp.sin(theta)], -1)
    tangent = jnp.stack([-jnp.sin(theta), jnp.cos(theta)], -1)
    pos = motion.center + motion.radius[..., None] * direction
    vel = (motion.radius * motion.omega)[..., None] * tangent
    return jnp.concatenate([pos, vel], -1)


def eval_angles_deg(n: int = 8) -> jax.Array:
    """The evaluation targets' angles 0, 45, ..., 315 degrees, shape ``[n]``."""
    return jnp.arange(n, dtype=jnp.float32) * (360.0 / n)


def eval_targets(moving: bool, n: int = 8) -> TargetMotion:
    """The ``n`` evaluation targets at distance 0.7, batched ``[n]``."""
    phase = jnp.deg2rad(eval_angles_deg(n))
    if moving:
        return circular(jnp.full((n,), EVAL_RADIUS), phase, EVAL_SPEED, clockwise=True)
    pos = EVAL_RADIUS * jnp.stack([jnp.cos(phase), jnp.sin(phase)], -1)
    return stationary(pos)


def sample_target(key: chex.PRNGKey, params) -> TargetMotion:
    """One training target from the distribution in the module docstring."""
    k_move, k_pos, k_r, k_ph, k_dir, k_v = jax.random.split(key, 6)
    still = stationary(jax.random.uniform(k_pos, (2,), minval=-1.0, maxval=1.0) * params.target_range)
    radius = jax.random.uniform(
        k_r, (), minval=MIN_TRAIN_RADIUS, maxval=jnp.maximum(params.target_range, MIN_TRAIN_RADIUS)
    )
    moving = circular(
        radius,
        jax.random.uniform(k_ph, (), maxval=2 * jnp.pi),
        jax.random.uniform(k_v, ()) * params.max_target_speed,
        clockwise=jax.random.bernoulli(k_dir),
    )
    is_moving = jax.random.uniform(k_move, ()) < params.moving_fraction
    return jax.tree.map(lambda m, s: jnp.where(is_moving, m, s), moving, still)
