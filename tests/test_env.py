"""The point-mass environment (paper appendix "Task Description"): shapes, the three-step
delay, clipping, rotation, noise, determinism and input validation."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.validation import ConfigError

KEY = jax.random.PRNGKey(0)

# Compiled once per module (eager vmap of the step is slow); the checks are the same.
STEP = jax.jit(plane.step)
RESET = jax.jit(plane.reset)
VSTEP = jax.jit(jax.vmap(plane.step, in_axes=(0, 0, 0, None)))  # keys, states, actions
VSTEP_ACTIONS = jax.jit(jax.vmap(plane.step, in_axes=(None, None, 0, None)))
N = 2000  # one batch size everywhere, so each vmapped function compiles once


def _state(pos=(0.0, 0.0), vel=(0.0, 0.0), acc=(0.0, 0.0), target=(0.5, 0.5)):
    return plane.init_state(jnp.array(pos), tg.stationary(jnp.array(target)), vel=vel, acc=acc)


def _assert_state_shapes(state: plane.EnvState, batch: tuple = ()):
    chex.assert_shape([state.pos, state.vel, state.acc], batch + (2,))
    chex.assert_type([state.pos, state.vel, state.acc], jnp.float32)
    chex.assert_shape(state.time, batch)
    chex.assert_type(state.time, jnp.int32)
    chex.assert_shape(state.target.center, batch + (2,))
    chex.assert_shape([state.target.radius, state.target.phase, state.target.omega], batch)


# ------------------------------------------------------------------------------------------
# Shapes and dtypes, single and vmapped


def test_reset_shapes_single_and_vmapped_over_keys(params, vreset):
    obs, state = RESET(KEY, params)
    chex.assert_shape(obs, (4,))
    chex.assert_type(obs, jnp.float32)
    _assert_state_shapes(state)
    assert int(state.time) == 0

    obs_b, state_b = vreset(jax.random.split(KEY, N), params)
    chex.assert_shape(obs_b, (N, 4))
    _assert_state_shapes(state_b, (N,))
    # different keys give different starts
    assert len({tuple(p) for p in np.asarray(state_b.pos)}) == N


def test_step_shapes_single_and_vmapped_over_keys_and_states(params, vreset):
    state = _state()
    obs, nxt, dist = STEP(KEY, state, jnp.array([0.3, -0.2]), params)
    chex.assert_shape(obs, (4,))
    chex.assert_shape(dist, ())
    chex.assert_type([obs, dist], jnp.float32)
    _assert_state_shapes(nxt)
    assert int(nxt.time) == 1

    n = N
    states = vreset(jax.random.split(KEY, n), params)[1]
    actions = jax.random.uniform(KEY, (n, 2), minval=-1, maxval=1)
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    obs_b, nxt_b, dist_b = VSTEP(keys, states, actions, params)
    chex.assert_shape(obs_b, (n, 4))
    chex.assert_shape(dist_b, (n,))
    _assert_state_shapes(nxt_b, (n,))


def test_step_vmapped_over_params(nf_params):
    gammas = jnp.array([0.0, 90.0, -90.0, 180.0])
    batched = nf_params.replace(rotation_deg=gammas)
    axes = jax.tree.map(lambda _: None, nf_params).replace(rotation_deg=0)
    state = _state()
    obs, nxt, dist = jax.jit(jax.vmap(plane.step, in_axes=(None, None, None, axes)))(
        KEY, state, jnp.array([1.0, 0.0]), batched
    )
    chex.assert_shape(obs, (4, 4))
    chex.assert_shape(dist, (4,))
    _assert_state_shapes(nxt, (4,))
    np.testing.assert_allclose(nxt.acc, [[5, 0], [0, -5], [0, 5], [-5, 0]], atol=1e-5)


def test_vmapped_step_equals_single_steps(params, vreset):
    n = N
    keys = jax.random.split(jax.random.PRNGKey(3), n)
    states = vreset(jax.random.split(KEY, n), params)[1]
    actions = jax.random.normal(KEY, (n, 2)) * 2.0
    b_obs, b_nxt, b_dist = VSTEP(keys, states, actions, params)
    for i in range(0, n, n // 5):
        s_i = jax.tree.map(lambda x: x[i], states)
        obs, nxt, dist = STEP(keys[i], s_i, actions[i], params)
        np.testing.assert_allclose(b_obs[i], obs, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(b_dist[i], dist, rtol=1e-6, atol=1e-7)
        for field in ("pos", "vel", "acc"):
            np.testing.assert_allclose(getattr(b_nxt, field)[i], getattr(nxt, field), rtol=1e-6, atol=1e-7)


def test_observe_and_target_vector_shapes(params):
    state = _state(pos=(0.1, 0.2), vel=(0.3, 0.4))
    obs = plane.observe(KEY, state, params)
    chex.assert_shape(obs, (4,))
    chex.assert_type(obs, jnp.float32)
    tv = plane.target_vector(state, params)
    chex.assert_shape(tv, (4,))
    chex.assert_type(tv, jnp.float32)
    np.testing.assert_allclose(tv, [0.5, 0.5, 0.0, 0.0], atol=1e-7)

    states = plane.EnvState(
        pos=jnp.zeros((N, 2)),
        vel=jnp.zeros((N, 2)),
        acc=jnp.zeros((N, 2)),
        target=tg.eval_targets(True, N),
        time=jnp.arange(N, dtype=jnp.int32),
    )
    obs_b = jax.jit(jax.vmap(plane.observe, in_axes=(0, 0, None)))(jax.random.split(KEY, N), states, params)
    chex.assert_shape(obs_b, (N, 4))
    chex.assert_type(obs_b, jnp.float32)
    tv_b = jax.jit(jax.vmap(plane.target_vector, in_axes=(0, None)))(states, params)
    chex.assert_shape(tv_b, (N, 4))
    np.testing.assert_allclose(np.linalg.norm(tv_b[:, :2], axis=-1), 0.7, rtol=1e-6)


def test_observe_without_noise_is_position_and_velocity(nf_params):
    state = _state(pos=(0.1, -0.2), vel=(0.3, -0.4), acc=(1.0, 2.0))
    np.testing.assert_array_equal(plane.observe(KEY, state, nf_params), np.asarray([0.1, -0.2, 0.3, -0.4], np.float32))


def test_rotation_matrix_and_rotate_control_shapes():
    R = plane.rotation_matrix(30.0)
    chex.assert_shape(R, (2, 2))
    chex.assert_type(R, jnp.float32)
    Rs = jax.vmap(plane.rotation_matrix)(jnp.array([0.0, 45.0, 90.0]))
    chex.assert_shape(Rs, (3, 2, 2))
    np.testing.assert_allclose(Rs[2], [[0.0, -1.0], [1.0, 0.0]], atol=1e-7)

    p = plane.EnvParams(rotation_deg=30.0)
    u = plane.rotate_control(jnp.array([0.5, 0.5]), p)
    chex.assert_shape(u, (2,))
    chex.assert_type(u, jnp.float32)
    ub = plane.rotate_control(jnp.ones((7, 2)) * 0.3, p)
    chex.assert_shape(ub, (7, 2))
    uv = jax.vmap(plane.rotate_control, in_axes=(0, None))(jnp.ones((7, 2)) * 0.3, p)
    np.testing.assert_allclose(ub, uv, rtol=1e-6)


# ------------------------------------------------------------------------------------------
# Dynamics


def test_three_step_delay_exact_values(nf_params):
    """A pulse u = [1, 0] at step 0: acceleration at step 1, velocity at step 2, position first
    at step 3 (a = kappa u = 5, v = dt a = 0.1, x = dt v = 0.002)."""
    dt, kappa = nf_params.dt, nf_params.kappa
    a1 = kappa * 1.0
    v2 = dt * a1
    x3 = dt * v2
    state = _state(target=(0.0, 0.0))
    actions = [jnp.array([1.0, 0.0])] + [jnp.zeros(2)] * 4
    states = [state]
    for u in actions:
        _, state, _ = STEP(KEY, state, u, nf_params)
        states.append(state)
    pos = np.array([s.pos for s in states])
    vel = np.array([s.vel for s in states])
    acc = np.array([s.acc for s in states])
    np.testing.assert_allclose(acc[:, 0], [0, a1, 0, 0, 0, 0], atol=1e-7)
    np.testing.assert_allclose(vel[:, 0], [0, 0, v2, v2, v2, v2], atol=1e-7)
    np.testing.assert_allclose(pos[:, 0], [0, 0, 0, x3, 2 * x3, 3 * x3], atol=1e-7)
    assert np.all(pos[:, 1] == 0) and np.all(vel[:, 1] == 0) and np.all(acc[:, 1] == 0)
    assert pos[2, 0] == 0.0 and pos[3, 0] > 0.0  # first movement exactly at step 3


def test_three_step_delay_through_rollout(nf_params, open_loop, jit_rollout):
    """The same pulse through ``rollout``: its Trajectory indexing (pos[t] after t steps)."""
    T = nf_params.episode_steps
    plan = jnp.zeros((T, 2)).at[0].set(jnp.array([0.0, -1.0]))
    traj = jit_rollout(KEY, open_loop, plan, nf_params, _state(target=(0.0, 0.0)))
    np.testing.assert_allclose(traj.acc[:3, 1], [0.0, -5.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(traj.vel[:4, 1], [0.0, 0.0, -0.1, -0.1], atol=1e-7)
    np.testing.assert_allclose(traj.pos[:5, 1], [0.0, 0.0, 0.0, -0.002, -0.004], atol=1e-7)
    # distance[t] = |pos[t+1] - target| with the target at the origin
    np.testing.assert_allclose(traj.distance[:4], [0.0, 0.0, 0.002, 0.004], atol=1e-7)


def test_position_clipped_at_walls(nf_params):
    state = _state(pos=(0.995, -0.995), vel=(1.0, -1.0))
    _, nxt, _ = STEP(KEY, state, jnp.zeros(2), nf_params)
    np.testing.assert_array_equal(nxt.pos, [1.0, -1.0])
    # stays at the wall while pushing outwards
    _, nxt2, _ = STEP(KEY, nxt, jnp.zeros(2), nf_params)
    np.testing.assert_array_equal(nxt2.pos, [1.0, -1.0])
    small = nf_params.replace(x_max=0.5)
    _, nxt3, _ = STEP(KEY, _state(pos=(0.49, 0.0), vel=(1.0, 0.0)), jnp.zeros(2), small)
    np.testing.assert_allclose(nxt3.pos, [0.5, 0.0])


def test_velocity_clipped_at_limits(nf_params):
    state = _state(vel=(0.99, -0.99), acc=(5.0, -5.0))
    _, nxt, _ = STEP(KEY, state, jnp.zeros(2), nf_params)
    np.testing.assert_array_equal(nxt.vel, [1.0, -1.0])
    slow = nf_params.replace(v_max=0.05)
    _, nxt2, _ = STEP(KEY, _state(vel=(0.0, 0.04), acc=(5.0, 5.0)), jnp.zeros(2), slow)
    np.testing.assert_allclose(nxt2.vel, [0.05, 0.05])


def test_acceleration_clipped_at_a_max(nf_params):
    # u = [1, 1] rotated by 45 degrees is [sqrt 2, 0]; kappa * sqrt 2 = 7.07 > a_max = 5
    p = nf_params.replace(rotation_deg=45.0)
    _, nxt, _ = STEP(KEY, _state(), jnp.array([1.0, 1.0]), p)
    np.testing.assert_allclose(nxt.acc, [5.0, 0.0], atol=1e-5)
    assert float(p.a_max) == 5.0
    # huge acceleration noise is clipped too
    noisy = nf_params.replace(zeta_a=100.0)
    _, nxt2, _ = STEP(KEY, _state(), jnp.zeros(2), noisy)
    assert np.all(np.abs(nxt2.acc) == 5.0)


@pytest.mark.parametrize(
    "u, u_eff",
    [([3.0, 0.0], [1.0, 0.0]), ([-3.0, 0.5], [-1.0, 0.5]), ([1e6, -1e6], [1.0, -1.0]), ([0.3, -0.7], [0.3, -0.7])],
)
def test_actions_clipped_to_u_max(nf_params, u, u_eff):
    _, a, _ = STEP(KEY, _state(), jnp.array(u), nf_params)
    _, b, _ = STEP(KEY, _state(), jnp.array(u_eff), nf_params)
    np.testing.assert_array_equal(a.acc, b.acc)
    np.testing.assert_allclose(a.acc, 5.0 * np.array(u_eff), rtol=1e-6)


def test_actions_clipped_before_rotation(nf_params):
    """At gamma = 0 the acceleration clip would hide a missing action clip; at 45 degrees
    u = [3, 0] must act as [1, 0]: acc = 5 [cos 45, -sin 45], inside a_max."""
    p = nf_params.replace(rotation_deg=45.0)
    _, a, _ = STEP(KEY, _state(), jnp.array([3.0, 0.0]), p)
    _, b, _ = STEP(KEY, _state(), jnp.array([1.0, 0.0]), p)
    np.testing.assert_array_equal(a.acc, b.acc)
    np.testing.assert_allclose(a.acc, 5.0 * np.array([np.sqrt(0.5), -np.sqrt(0.5)]), rtol=1e-5)


def test_u_max_sets_action_and_acceleration_bounds(nf_params):
    p = nf_params.replace(u_max=0.5)
    _, nxt, _ = STEP(KEY, _state(), jnp.array([1.0, -0.2]), p)
    np.testing.assert_allclose(nxt.acc, [2.5, -1.0], rtol=1e-6)
    np.testing.assert_allclose(plane.rotate_control(jnp.array([2.0, -2.0]), p), [0.5, -0.5])


def test_rotation_90_degrees_matches_formula(nf_params):
    p = nf_params.replace(rotation_deg=90.0)
    u = jnp.array([1.0, 0.0])
    g = np.deg2rad(90.0)
    expected_u = np.array([1.0, 0.0]) @ np.array([[np.cos(g), -np.sin(g)], [np.sin(g), np.cos(g)]])
    np.testing.assert_allclose(expected_u, [0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(plane.rotate_control(u, p), expected_u, atol=1e-6)
    _, nxt, _ = STEP(KEY, _state(), u, p)
    np.testing.assert_allclose(nxt.acc, [0.0, -5.0], atol=1e-5)
    # and u = [0, 1] -> [1, 0]
    _, nxt2, _ = STEP(KEY, _state(), jnp.array([0.0, 1.0]), p)
    np.testing.assert_allclose(nxt2.acc, [5.0, 0.0], atol=1e-5)


def test_rotation_zero_is_identity_and_rotations_preserve_norm(nf_params):
    u = jax.random.uniform(KEY, (50, 2), minval=-1, maxval=1)
    np.testing.assert_array_equal(plane.rotate_control(u, nf_params), u)
    _, nxt, _ = VSTEP_ACTIONS(KEY, _state(), u, nf_params)
    np.testing.assert_allclose(nxt.acc, 5.0 * u, rtol=1e-6)
    for gamma in (33.0, -120.0, 180.0):
        r = plane.rotate_control(u, nf_params.replace(rotation_deg=gamma))
        np.testing.assert_allclose(np.linalg.norm(r, axis=-1), np.linalg.norm(u, axis=-1), rtol=1e-5)
        g = np.deg2rad(gamma)
        R = np.array([[np.cos(g), -np.sin(g)], [np.sin(g), np.cos(g)]])
        np.testing.assert_allclose(r, np.asarray(u, np.float64) @ R, atol=1e-6)


def test_distance_is_to_target_at_next_step(nf_params):
    motion = tg.circular(0.7, 0.0, 0.5)
    state = plane.init_state(jnp.array([0.1, 0.2]), motion)
    _, nxt, dist = STEP(KEY, state, jnp.zeros(2), nf_params)
    target1 = tg.target_at(motion, 1, nf_params.dt)
    np.testing.assert_allclose(dist, np.linalg.norm(np.asarray(nxt.pos) - np.asarray(target1[:2])), rtol=1e-6)
    np.testing.assert_allclose(plane.target_vector(nxt, nf_params), target1, rtol=1e-6)


# ------------------------------------------------------------------------------------------
# Noise and determinism


def test_noise_levels_are_standard_deviations():
    """Process noise zeta and observation noise xi are standard deviations (DEVELOPERS.md)."""
    p = plane.EnvParams(zeta_x=0.01, zeta_v=0.02, zeta_a=0.03, xi_x=0.04, xi_v=0.05)
    keys = jax.random.split(KEY, N)
    states = jax.tree.map(lambda x: jnp.broadcast_to(x, (N,) + x.shape), _state())
    obs, nxt, _ = VSTEP(keys, states, jnp.zeros((N, 2)), p)
    np.testing.assert_allclose(np.std(nxt.pos), 0.01, rtol=0.05)
    np.testing.assert_allclose(np.std(nxt.vel), 0.02, rtol=0.05)
    np.testing.assert_allclose(np.std(nxt.acc), 0.03, rtol=0.05)
    np.testing.assert_allclose(np.std(obs[:, :2] - nxt.pos), 0.04, rtol=0.05)
    np.testing.assert_allclose(np.std(obs[:, 2:] - nxt.vel), 0.05, rtol=0.05)
    assert abs(float(np.mean(nxt.pos))) < 0.01 * 4 / np.sqrt(2 * N)


def test_same_key_same_noisy_step_different_keys_differ(params):
    state = _state(pos=(0.1, 0.1))
    u = jnp.array([0.5, -0.5])
    a = STEP(jax.random.PRNGKey(7), state, u, params)
    b = STEP(jax.random.PRNGKey(7), state, u, params)
    c = STEP(jax.random.PRNGKey(8), state, u, params)
    chex.assert_trees_all_equal(a, b)
    assert not np.allclose(a[0], c[0], rtol=0, atol=1e-9)
    assert not np.allclose(a[1].pos, c[1].pos, rtol=0, atol=1e-9)


def test_noise_free_step_is_key_independent(nf_params):
    state = _state(pos=(0.1, 0.1), vel=(0.2, -0.3), acc=(1.0, 1.0))
    a = STEP(jax.random.PRNGKey(1), state, jnp.array([0.5, -0.5]), nf_params)
    b = STEP(jax.random.PRNGKey(2), state, jnp.array([0.5, -0.5]), nf_params)
    chex.assert_trees_all_equal(a, b)


# ------------------------------------------------------------------------------------------
# Training distribution


def test_reset_start_positions_within_start_range(vreset):
    p = plane.EnvParams(start_range=0.3)
    _, states = vreset(jax.random.split(KEY, N), p)
    pos = np.asarray(states.pos)
    assert np.all(np.abs(pos) <= 0.3 + 1e-7)
    assert np.abs(pos).max() > 0.29  # the range is used, not a smaller one
    assert pos.min() < -0.29 and pos.max() > 0.29
    assert np.all(np.asarray(states.vel) == 0) and np.all(np.asarray(states.acc) == 0)
    assert np.all(np.asarray(states.time) == 0)


# ------------------------------------------------------------------------------------------
# Bad input


@pytest.mark.parametrize(
    "field, value",
    [
        ("dt", 0.0),
        ("dt", -0.02),
        ("dt", float("nan")),
        ("kappa", 0.0),
        ("zeta_x", -0.1),
        ("zeta_v", -1e-3),
        ("zeta_a", -1.0),
        ("xi_x", -0.001),
        ("xi_v", float("-inf")),
        ("rotation_deg", float("nan")),
        ("rotation_deg", float("inf")),
        ("rotation_deg", float("-inf")),
        ("moving_fraction", 1.5),
        ("episode_steps", 0),
        ("episode_steps", -10),
        ("episode_steps", 2.5),
        ("episode_steps", True),
    ],
)
def test_validate_rejects_bad_fields(field, value):
    with pytest.raises(ConfigError, match=field):
        plane.EnvParams(**{field: value}).validate()


def test_validate_accepts_paper_defaults_and_edge_values():
    p = plane.EnvParams()
    assert p.validate() is p
    plane.EnvParams(rotation_deg=-720.0, moving_fraction=1.0).noise_free().validate()


@pytest.mark.parametrize("shape", [(3,), (1, 2), (), (2, 2)])
def test_step_rejects_wrong_action_shape(params, shape):
    with pytest.raises(ValueError, match=str(shape).replace("(", r"\(").replace(")", r"\)")):
        plane.step(KEY, _state(), jnp.zeros(shape), params)


def test_step_rejects_integer_actions(params):
    with pytest.raises(ValueError, match="float"):
        plane.step(KEY, _state(), jnp.array([1, 0]), params)


def test_init_state_rejects_wrong_position_shape():
    with pytest.raises(AssertionError):
        plane.init_state(jnp.zeros(3), tg.stationary(jnp.zeros(2)))
