"""Property-based checks of the environment step (hypothesis): from any finite in-bounds state,
with any finite action (huge ones included) and any rotation, with or without noise, the next
state is finite and inside the position, velocity and acceleration bounds."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxtp.envs import plane
from jaxtp.envs import targets as tg

STEP = jax.jit(plane.step)  # compiled once; every example below reuses it
PARAMS = plane.EnvParams()
X_MAX, V_MAX, A_MAX = float(PARAMS.x_max), float(PARAMS.v_max), float(PARAMS.a_max)

SETTINGS = settings(max_examples=50, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def f32(lo: float | None = None, hi: float | None = None):
    """Finite float32 numbers in ``[lo, hi]`` (unbounded when None)."""
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, width=32)


def _pair(bound):
    return st.tuples(f32(-bound, bound), f32(-bound, bound))


actions = st.tuples(f32(), f32())  # any finite float32, up to +-3.4e38
gammas = st.one_of(f32(-720.0, 720.0), f32())
targets = st.tuples(f32(-1, 1), f32(-1, 1), f32(0.125, 0.875), f32(-5, 5))


def _state(pos, vel, acc, target, time):
    cx, cy, radius, omega = target
    motion = tg.TargetMotion(
        center=jnp.array([cx, cy], jnp.float32),
        radius=jnp.float32(radius),
        phase=jnp.float32(0.3),
        omega=jnp.float32(omega),
    )
    s = plane.init_state(jnp.array(pos, jnp.float32), motion, vel=vel, acc=acc)
    return s.replace(time=jnp.int32(time))


def _check_next(state, nxt, obs, dist):
    pos, vel, acc = (np.asarray(x) for x in (nxt.pos, nxt.vel, nxt.acc))
    for x in (pos, vel, acc, np.asarray(obs), np.asarray(dist)):
        assert np.all(np.isfinite(x)), x
    assert np.all(np.abs(pos) <= X_MAX), pos
    assert np.all(np.abs(vel) <= V_MAX), vel
    assert np.all(np.abs(acc) <= A_MAX), acc
    assert float(dist) >= 0.0
    assert int(nxt.time) == int(state.time) + 1


@SETTINGS
@given(
    pos=_pair(X_MAX),
    vel=_pair(V_MAX),
    acc=_pair(A_MAX),
    action=actions,
    gamma=gammas,
    noise=st.booleans(),
    seed=st.integers(0, 2**31 - 1),
    target=targets,
    time=st.integers(0, 10_000),
)
def test_step_stays_finite_and_in_bounds(pos, vel, acc, action, gamma, noise, seed, target, time):
    params = PARAMS.replace(rotation_deg=gamma)
    if not noise:
        params = params.noise_free()
    state = _state(pos, vel, acc, target, time)
    obs, nxt, dist = STEP(jax.random.PRNGKey(seed), state, jnp.array(action, jnp.float32), params)
    _check_next(state, nxt, obs, dist)


@SETTINGS
@given(
    pos=_pair(X_MAX),
    vel=_pair(V_MAX),
    acc=_pair(A_MAX),
    action=actions,
    gamma=gammas,
    big_noise=f32(0.0, 10.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_step_in_bounds_even_with_large_noise(pos, vel, acc, action, gamma, big_noise, seed):
    """Clipping after the noise: even a noise std of 10 cannot leave the bounds."""
    params = PARAMS.replace(rotation_deg=gamma, zeta_x=big_noise, zeta_v=big_noise, zeta_a=big_noise)
    state = _state(pos, vel, acc, (0.0, 0.0, 0.5, -1.0), 0)
    obs, nxt, dist = STEP(jax.random.PRNGKey(seed), state, jnp.array(action, jnp.float32), params)
    _check_next(state, nxt, obs, dist)


@SETTINGS
@given(action=actions, gamma=f32(-720.0, 720.0))
def test_acceleration_is_kappa_times_clipped_rotated_action(action, gamma):
    """Noise-free from rest: acc = clip(kappa * clip(u) @ R(gamma), -a_max, a_max)."""
    params = PARAMS.noise_free().replace(rotation_deg=gamma)
    state = _state((0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0, 0.5, 0.0), 0)
    _, nxt, _ = STEP(jax.random.PRNGKey(0), state, jnp.array(action, jnp.float32), params)
    u = np.clip(np.array(action, np.float64), -1.0, 1.0)
    g = np.deg2rad(gamma)
    R = np.array([[np.cos(g), -np.sin(g)], [np.sin(g), np.cos(g)]])
    expected = np.clip(5.0 * u @ R, -A_MAX, A_MAX)
    np.testing.assert_allclose(nxt.acc, expected, atol=1e-4)
    np.testing.assert_array_equal(nxt.pos, 0.0)
    np.testing.assert_array_equal(nxt.vel, 0.0)
