"""Targets: the 8 evaluation targets (stationary and moving clockwise at 0.5 on the circle of
radius 0.7) and the training distribution."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp.envs import plane
from jaxtp.envs import targets as tg

DT = 0.02
T = 200
STEPS = jnp.arange(T + 1)
# target_at for every step of every evaluation target: [8, T+1, 4]
TARGETS_OVER_TIME = jax.jit(jax.vmap(jax.vmap(tg.target_at, in_axes=(None, 0, None)), in_axes=(0, None, None)))
SAMPLE = jax.jit(jax.vmap(tg.sample_target, in_axes=(0, None)))
N_SAMPLES = 2000
SAMPLE_KEYS = jax.random.split(jax.random.PRNGKey(0), N_SAMPLES)


def _motion_shapes(m: tg.TargetMotion, batch=()):
    chex.assert_shape(m.center, batch + (2,))
    chex.assert_shape([m.radius, m.phase, m.omega], batch)
    chex.assert_type([m.center, m.radius, m.phase, m.omega], jnp.float32)


def test_constructor_shapes_and_dtypes():
    _motion_shapes(tg.stationary([0.1, 0.2]))
    _motion_shapes(tg.stationary(jnp.zeros((5, 2))), (5,))
    _motion_shapes(tg.circular(0.7, 0.0, 0.5))
    _motion_shapes(tg.circular(jnp.full((3,), 0.7), jnp.zeros(3), 0.5), (3,))
    _motion_shapes(tg.eval_targets(False), (8,))
    _motion_shapes(tg.eval_targets(True), (8,))
    angles = tg.eval_angles_deg()
    chex.assert_shape(angles, (8,))
    chex.assert_type(angles, jnp.float32)
    np.testing.assert_array_equal(angles, np.arange(8) * 45.0)


def test_target_at_shapes_single_and_vmapped():
    v = tg.target_at(tg.circular(0.7, 0.0, 0.5), 3, DT)
    chex.assert_shape(v, (4,))
    chex.assert_type(v, jnp.float32)
    batched = tg.target_at(tg.eval_targets(True), 3, DT)  # batched motion, broadcast
    chex.assert_shape(batched, (8, 4))
    over_time = TARGETS_OVER_TIME(tg.eval_targets(True), STEPS, DT)
    chex.assert_shape(over_time, (8, T + 1, 4))
    np.testing.assert_allclose(over_time[:, 3], batched, rtol=1e-6, atol=1e-7)


def test_sample_target_shapes_single_and_vmapped(params):
    _motion_shapes(tg.sample_target(jax.random.PRNGKey(0), params))
    _motion_shapes(SAMPLE(SAMPLE_KEYS, params), (N_SAMPLES,))


def test_stationary_eval_targets_fixed_on_radius_07_at_45_degree_offsets():
    v = np.asarray(TARGETS_OVER_TIME(tg.eval_targets(False), STEPS, DT))
    angles = np.deg2rad(np.arange(8) * 45.0)
    expected = 0.7 * np.stack([np.cos(angles), np.sin(angles)], -1)
    np.testing.assert_allclose(v[:, 0, :2], expected, atol=1e-6)
    np.testing.assert_array_equal(v[:, :, :2], np.broadcast_to(v[:, :1, :2], v[:, :, :2].shape))
    np.testing.assert_array_equal(v[:, :, 2:], 0.0)


def test_moving_eval_targets_clockwise_on_circle_at_speed_05():
    v = np.asarray(TARGETS_OVER_TIME(tg.eval_targets(True), STEPS, DT), np.float64)
    pos, vel = v[..., :2], v[..., 2:]
    # starts where the stationary targets are
    angles0 = np.deg2rad(np.arange(8) * 45.0)
    np.testing.assert_allclose(pos[:, 0], 0.7 * np.stack([np.cos(angles0), np.sin(angles0)], -1), atol=1e-6)
    # on the circle of radius 0.7 about the origin at every step
    np.testing.assert_allclose(np.linalg.norm(pos, axis=-1), 0.7, rtol=1e-6)
    # reported speed 0.5
    np.testing.assert_allclose(np.linalg.norm(vel, axis=-1), 0.5, rtol=1e-6)
    # finite-difference speed 0.5 (the chord is shorter than the arc by ~1e-8 relative)
    fd = np.diff(pos, axis=1) / DT
    np.testing.assert_allclose(np.linalg.norm(fd, axis=-1), 0.5, rtol=1e-3)
    # the reported velocity is the derivative: central differences match it
    central = (pos[:, 2:] - pos[:, :-2]) / (2 * DT)
    np.testing.assert_allclose(central, vel[:, 1:-1], atol=1e-3)
    # clockwise: the angle decreases, and the velocity is perpendicular to the radius
    cross = pos[..., 0] * vel[..., 1] - pos[..., 1] * vel[..., 0]
    assert np.all(cross < 0)
    np.testing.assert_allclose(np.sum(pos * vel, -1), 0.0, atol=1e-6)
    # at angle 0 the target moves straight down
    np.testing.assert_allclose(vel[0, 0], [0.0, -0.5], atol=1e-6)


def test_moving_eval_target_angle_exact():
    """theta(t) = theta0 - (0.5 / 0.7) t dt for every target and step."""
    m = tg.eval_targets(True)
    np.testing.assert_allclose(m.omega, -0.5 / 0.7, rtol=1e-6)
    np.testing.assert_array_equal(m.radius, np.float32(0.7))
    np.testing.assert_array_equal(m.center, 0.0)
    v = np.asarray(TARGETS_OVER_TIME(m, STEPS, DT), np.float64)
    theta = np.arctan2(v[..., 1], v[..., 0])
    theta0 = np.deg2rad(np.arange(8) * 45.0)[:, None]
    expected = theta0 - (0.5 / 0.7) * np.arange(T + 1)[None, :] * DT
    wrapped = np.angle(np.exp(1j * (theta - expected)))
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-5)
    # total travelled angle over the episode: 4 s * 0.714 rad/s
    unwrapped = np.unwrap(theta, axis=1)
    np.testing.assert_allclose(unwrapped[:, -1] - unwrapped[:, 0], -(0.5 / 0.7) * T * DT, atol=1e-5)
    assert np.all(np.diff(unwrapped, axis=1) < 0)


def test_circular_counter_clockwise_and_center():
    m = tg.circular(0.2, 0.0, 0.3, clockwise=False, center=(0.1, -0.1))
    assert float(m.omega) == pytest.approx(1.5)
    v0 = tg.target_at(m, 0, DT)
    np.testing.assert_allclose(v0, [0.3, -0.1, 0.0, 0.3], atol=1e-6)


def test_training_stationary_targets_within_target_range():
    p = plane.EnvParams(target_range=0.5, moving_fraction=0.0)
    m = SAMPLE(SAMPLE_KEYS, p)
    np.testing.assert_array_equal(m.omega, 0.0)
    np.testing.assert_array_equal(m.radius, 0.0)
    center = np.asarray(m.center)
    assert np.all(np.abs(center) <= 0.5 + 1e-7)
    assert center.min() < -0.49 and center.max() > 0.49
    v = jax.vmap(tg.target_at, in_axes=(0, None, None))(m, 7, DT)
    np.testing.assert_array_equal(v[..., 2:], 0.0)
    np.testing.assert_array_equal(v[..., :2], center)


def test_training_moving_targets_speed_bounded_and_both_directions():
    p = plane.EnvParams(target_range=0.6, moving_fraction=1.0, max_target_speed=0.3)
    m = SAMPLE(SAMPLE_KEYS, p)
    radius, omega = np.asarray(m.radius), np.asarray(m.omega)
    speed = np.abs(radius * omega)
    assert np.all(speed <= 0.3 + 1e-6)
    assert speed.max() > 0.29
    assert np.all(speed > 0)  # every target moves
    assert np.all((radius >= tg.MIN_TRAIN_RADIUS - 1e-7) & (radius <= 0.6 + 1e-7))
    np.testing.assert_array_equal(m.center, 0.0)
    frac_cw = np.mean(omega < 0)
    assert 0.4 < frac_cw < 0.6  # clockwise and counter-clockwise equally likely
    # the target vector's velocity has the sampled speed
    v = jax.vmap(tg.target_at, in_axes=(0, None, None))(m, 7, DT)
    np.testing.assert_allclose(np.linalg.norm(v[:, 2:], axis=-1), speed, rtol=1e-5, atol=1e-7)


def test_training_moving_fraction_is_respected():
    p = plane.EnvParams(moving_fraction=0.25)
    m = SAMPLE(SAMPLE_KEYS, p)
    frac = np.mean(np.asarray(m.radius) > 0)
    assert 0.2 < frac < 0.3


def test_reset_targets_follow_the_training_distribution(vreset):
    p = plane.EnvParams(target_range=0.4, moving_fraction=0.0)
    _, states = vreset(SAMPLE_KEYS, p)
    assert np.all(np.abs(np.asarray(states.target.center)) <= 0.4 + 1e-7)
    np.testing.assert_array_equal(states.target.omega, 0.0)
