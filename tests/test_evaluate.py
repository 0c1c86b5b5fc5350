"""Rollouts and the 8-target evaluation: shapes, the cost J, gamma sweeps."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxtp import evaluate as ev
from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.rollout import Trajectory, cost_J

KEY = jax.random.PRNGKey(0)
T = 200


def _assert_traj_shapes(traj: Trajectory, batch=()):
    chex.assert_shape([traj.obs, traj.target], batch + (T + 1, 4))
    chex.assert_shape(traj.action, batch + (T, 2))
    chex.assert_shape([traj.pos, traj.vel, traj.acc], batch + (T + 1, 2))
    chex.assert_shape(traj.distance, batch + (T,))
    chex.assert_type([traj.obs, traj.target, traj.action, traj.pos, traj.vel, traj.acc, traj.distance], jnp.float32)


def _assert_result_shapes(res: ev.EvalResult):
    chex.assert_shape(res.J, ())
    chex.assert_shape(res.J_per_target, (8,))
    chex.assert_type([res.J, res.J_per_target], jnp.float32)
    _assert_traj_shapes(res.traj, (8,))


STEP = jax.jit(plane.step)


def test_rollout_shapes_single_and_vmapped(lqr, params, jit_rollout, lqr_eval_noisy):
    """Single rollout shapes; the vmapped rollout is the one inside evaluate (8 episodes, keys
    ``split(key, 8)``): each of its episodes equals the single rollout with that key and state."""
    controller, K = lqr
    state = plane.init_state(jnp.zeros(2), tg.stationary(jnp.array([0.3, 0.3])))
    traj = jit_rollout(KEY, controller, K, params, state)
    _assert_traj_shapes(traj)
    chex.assert_shape(cost_J(traj, params.dt), ())
    traj_b = lqr_eval_noisy["moving"].traj
    _assert_traj_shapes(traj_b, (8,))
    chex.assert_shape(cost_J(traj_b, params.dt), (8,))
    states = ev.eval_states(True)
    keys = jax.random.split(KEY, 8)
    for i in (0, 5):
        one = jit_rollout(keys[i], controller, K, params, jax.tree.map(lambda x: x[i], states))
        chex.assert_trees_all_close(jax.tree.map(lambda x: x[i], traj_b), one, rtol=1e-5, atol=1e-6)


def test_rollout_is_consistent_with_the_environment(lqr, nf_params, jit_rollout):
    """Trajectory fields line up: obs[t] and target[t] are what the controller saw at step t,
    action[t] what it did; replaying the actions with plane.step reproduces the episode."""
    controller, K = lqr
    state = plane.init_state(jnp.zeros(2), tg.circular(0.7, 1.0, 0.5))
    traj = jax.device_get(jit_rollout(KEY, controller, K, nf_params, state))
    expected_actions = jax.vmap(controller.act, in_axes=(None, None, 0, 0, None))(
        K, (), traj.obs[:-1], traj.target[:-1], KEY
    )[0]
    np.testing.assert_allclose(traj.action, expected_actions, rtol=1e-5, atol=1e-6)
    targets = jax.vmap(tg.target_at, in_axes=(None, 0, None))(state.target, jnp.arange(T + 1), nf_params.dt)
    np.testing.assert_allclose(traj.target, targets, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(
        traj.distance, np.linalg.norm(traj.pos[1:] - traj.target[1:, :2], axis=-1), rtol=1e-5, atol=1e-7
    )
    np.testing.assert_allclose(traj.obs, np.concatenate([traj.pos, traj.vel], -1), atol=1e-7)  # no noise
    assert np.all(traj.pos[0] == 0) and np.all(traj.vel[0] == 0)
    s = state
    for t in range(12):
        _, s, dist = STEP(KEY, s, jnp.asarray(traj.action[t]), nf_params)
        np.testing.assert_allclose(s.pos, traj.pos[t + 1], atol=1e-6)
        np.testing.assert_allclose(s.vel, traj.vel[t + 1], atol=1e-6)
        np.testing.assert_allclose(s.acc, traj.acc[t + 1], atol=1e-6)
        np.testing.assert_allclose(dist, traj.distance[t], atol=1e-6)


def test_noise_free_rollouts_key_independent_noisy_depend_on_key(lqr, params, nf_params, lqr_eval_nf, lqr_eval_noisy):
    controller, K = lqr
    nf_other = ev.evaluate_both(jax.random.PRNGKey(2), controller, K, nf_params)
    noisy_same = ev.evaluate_both(KEY, controller, K, params)
    noisy_other = ev.evaluate_both(jax.random.PRNGKey(2), controller, K, params)
    for cond in ("stationary", "moving"):
        chex.assert_trees_all_equal(nf_other[cond].traj, lqr_eval_nf[cond].traj)
        chex.assert_trees_all_equal(noisy_same[cond].traj, lqr_eval_noisy[cond].traj)
        assert not np.allclose(noisy_other[cond].traj.pos, lqr_eval_noisy[cond].traj.pos, rtol=0, atol=1e-7)
        assert not np.allclose(noisy_other[cond].traj.obs, lqr_eval_noisy[cond].traj.obs, rtol=0, atol=1e-7)


def test_eval_states_at_origin_at_rest():
    for moving in (False, True):
        s = ev.eval_states(moving)
        chex.assert_shape([s.pos, s.vel, s.acc], (8, 2))
        chex.assert_shape(s.time, (8,))
        chex.assert_type(s.time, jnp.int32)
        assert np.all(np.asarray(s.pos) == 0) and np.all(np.asarray(s.vel) == 0) and np.all(np.asarray(s.acc) == 0)
        np.testing.assert_allclose(
            np.linalg.norm(jax.vmap(plane.target_vector, in_axes=(0, None))(s, plane.EnvParams())[:, :2], axis=-1),
            0.7,
            rtol=1e-6,
        )
        assert bool(np.all(np.asarray(s.target.omega) < 0)) == moving


def test_evaluate_shapes_and_agreement_with_evaluate_both(lqr, nf_params, lqr_eval_nf):
    controller, K = lqr
    assert set(lqr_eval_nf) == {"stationary", "moving"}
    for name in ("stationary", "moving"):
        _assert_result_shapes(lqr_eval_nf[name])
        np.testing.assert_allclose(lqr_eval_nf[name].J, np.mean(np.asarray(lqr_eval_nf[name].J_per_target)), rtol=1e-6)
    # evaluate() compiles once per condition; the moving one is checked against evaluate_both
    res = ev.evaluate(KEY, controller, K, nf_params, True)
    _assert_result_shapes(res)
    np.testing.assert_allclose(res.J_per_target, lqr_eval_nf["moving"].J_per_target, rtol=1e-5)
    np.testing.assert_allclose(res.traj.target, lqr_eval_nf["moving"].traj.target, rtol=1e-6)
    # the two conditions really are different tasks
    assert not np.allclose(lqr_eval_nf["stationary"].traj.target, lqr_eval_nf["moving"].traj.target)


def test_J_is_dt_times_sum_of_distances_by_hand(lqr_eval_nf, lqr_eval_noisy):
    dt = 0.02
    for results in (lqr_eval_nf, lqr_eval_noisy):
        for cond in ("stationary", "moving"):
            res = results[cond]
            pos = np.asarray(res.traj.pos, np.float64)  # [8, T+1, 2]
            target = np.asarray(res.traj.target, np.float64)[..., :2]
            by_hand = dt * np.sum(np.linalg.norm(pos[:, 1:] - target[:, 1:], axis=-1), axis=-1)
            np.testing.assert_allclose(res.J_per_target, by_hand, rtol=1e-5)
            np.testing.assert_allclose(res.J, by_hand.mean(), rtol=1e-5)
            # step 0 (the start, at distance 0.7) is not part of J
            assert not np.allclose(res.J_per_target, by_hand + dt * 0.7, rtol=1e-3)


def test_gamma_sweep_shapes_and_agreement_with_evaluate(lqr, nf_params, lqr_sweep_nf, lqr_eval_nf):
    controller, K = lqr
    gammas, sweep = lqr_sweep_nf
    G = gammas.shape[0]
    assert set(sweep) == {"stationary", "moving"}
    chex.assert_shape([sweep["stationary"], sweep["moving"]], (G, 8))
    chex.assert_type([sweep["stationary"], sweep["moving"]], jnp.float32)
    # gamma 0 of the sweep is the plain evaluation
    i0 = int(np.flatnonzero(np.asarray(gammas) == 0.0)[0])
    np.testing.assert_allclose(sweep["stationary"][i0], lqr_eval_nf["stationary"].J_per_target, rtol=1e-5)
    np.testing.assert_allclose(sweep["moving"][i0], lqr_eval_nf["moving"].J_per_target, rtol=1e-5)
    # and gamma 60 of the sweep equals evaluate_both at gamma 60
    i60 = int(np.flatnonzero(np.asarray(gammas) == 60.0)[0])
    at60 = ev.evaluate_both(KEY, controller, K, nf_params.replace(rotation_deg=60.0))
    np.testing.assert_allclose(sweep["stationary"][i60], at60["stationary"].J_per_target, rtol=1e-5)
    np.testing.assert_allclose(sweep["moving"][i60], at60["moving"].J_per_target, rtol=1e-5)


def test_sweep_gammas_exact_15_degree_steps():
    g = ev.sweep_gammas()
    chex.assert_shape(g, (25,))
    chex.assert_type(g, jnp.float32)
    np.testing.assert_array_equal(g, -180.0 + 15.0 * np.arange(25))
    chex.assert_shape(ev.sweep_gammas(45.0), (9,))
