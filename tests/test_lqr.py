"""The LQR baseline (paper appendix "LQR Baseline"): the gain, the control law and its
performance on the 8-target task."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp import evaluate as ev
from jaxtp.baselines.lqr import PAPER_K, LQRController, lqr_action, lqr_gain, lqr_matrices
from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.validation import ConfigError

KEY = jax.random.PRNGKey(0)


# ------------------------------------------------------------------------------------------
# Gain


def test_gain_equals_paper_K():
    K = lqr_gain()
    chex.assert_shape(K, (2, 4))
    assert K.dtype == np.float64
    np.testing.assert_allclose(K, PAPER_K, atol=1e-6, rtol=0)
    Kj = LQRController.params()
    chex.assert_shape(Kj, (2, 4))
    chex.assert_type(Kj, jnp.float32)
    np.testing.assert_allclose(Kj, PAPER_K, atol=1e-6)


def test_gain_closed_form():
    """For these decoupled double integrators K = [sqrt(q/r), sqrt(2 sqrt(q/r) / kappa + qv/r)]."""
    for kappa in (2.0, 5.0, 10.0):
        K = lqr_gain(kappa)
        kp = np.sqrt(1.0 / 0.1)
        kv = np.sqrt(2 * kp / kappa + 0.1 / 0.1)
        np.testing.assert_allclose(K, [[kp, 0, kv, 0], [0, kp, 0, kv]], atol=1e-6)


def test_lqr_matrices_as_in_the_appendix():
    A, B, Q, R = lqr_matrices(5.0)
    chex.assert_shape([A, Q], (4, 4))
    chex.assert_shape(B, (4, 2))
    chex.assert_shape(R, (2, 2))
    np.testing.assert_array_equal(A, [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]])
    np.testing.assert_array_equal(B, [[0, 0], [0, 0], [5, 0], [0, 5]])
    np.testing.assert_array_equal(Q, np.diag([1, 1, 0.1, 0.1]))
    np.testing.assert_array_equal(R, np.diag([0.1, 0.1]))


@pytest.mark.parametrize("kappa", [0.0, -1.0, float("nan"), float("inf"), "x"])
def test_lqr_matrices_reject_bad_kappa(kappa):
    with pytest.raises(ConfigError, match="kappa"):
        lqr_matrices(kappa)


# ------------------------------------------------------------------------------------------
# Control law


def test_lqr_action_shapes_single_batched_and_vmapped():
    K = LQRController.params()
    obs = jnp.array([0.1, -0.1, 0.0, 0.0])
    target = jnp.zeros(4)
    u = lqr_action(K, obs, target)
    chex.assert_shape(u, (2,))
    chex.assert_type(u, jnp.float32)
    obs_b = jax.random.uniform(KEY, (8, 4), minval=-0.2, maxval=0.2)
    u_b = lqr_action(K, obs_b, jnp.zeros((8, 4)))
    chex.assert_shape(u_b, (8, 2))
    u_v = jax.vmap(lqr_action, in_axes=(None, 0, None))(K, obs_b, target)
    chex.assert_shape(u_v, (8, 2))
    np.testing.assert_allclose(u_b, u_v, rtol=1e-6)


def test_lqr_action_values_and_clipping():
    K = LQRController.params()
    # small error: u = -K (y - x~), unclipped
    obs = jnp.array([0.0, 0.0, 0.0, 0.0])
    target = jnp.array([0.1, -0.05, 0.0, 0.0])
    np.testing.assert_allclose(lqr_action(K, obs, target), -PAPER_K @ (np.asarray(obs) - np.asarray(target)), rtol=1e-6)
    # velocity error counts too
    u = lqr_action(K, jnp.array([0.0, 0.0, 0.1, 0.0]), jnp.zeros(4))
    np.testing.assert_allclose(u, [-0.150496215, 0.0], rtol=1e-6)
    # large error: clipped to +-u_max, per component
    u = lqr_action(K, jnp.zeros(4), jnp.array([0.7, -0.7, 0.0, 0.0]))
    np.testing.assert_array_equal(u, [1.0, -1.0])
    u = lqr_action(K, jnp.zeros(4), jnp.array([0.7, 0.01, 0.0, 0.0]), u_max=0.5)
    np.testing.assert_allclose(u, [0.5, 0.0316227766], rtol=1e-6)


def test_controller_interface():
    c = LQRController()
    K = LQRController.params()
    assert c.init_carry(K) == ()
    u, carry = c.act(K, (), jnp.zeros(4), jnp.array([0.7, 0.0, 0.0, 0.0]), KEY)
    assert carry == ()
    np.testing.assert_array_equal(u, [1.0, 0.0])
    assert hash(c) == hash(LQRController())  # static, so one compile per controller kind


@pytest.mark.parametrize("shape", [(3,), (5,), (), (4, 3)])
def test_lqr_action_rejects_wrong_obs_shape(shape):
    with pytest.raises(ValueError, match="obs"):
        lqr_action(LQRController.params(), jnp.zeros(shape), jnp.zeros(4))


def test_lqr_action_rejects_wrong_target_shape():
    with pytest.raises(ValueError, match="target"):
        lqr_action(LQRController.params(), jnp.zeros(4), jnp.zeros(2))


# ------------------------------------------------------------------------------------------
# Performance on the task


def test_lqr_reaches_every_stationary_target_without_noise(lqr_eval_nf):
    res = lqr_eval_nf["stationary"]
    final = np.asarray(res.traj.distance[:, -1])
    assert final.shape == (8,)
    assert np.all(final < 0.01), final
    assert np.all(np.abs(np.asarray(res.traj.vel[:, -1])) < 0.01)
    # all eight targets reached from the centre, each in its own direction
    end = np.asarray(res.traj.pos[:, -1])
    angles = np.rad2deg(np.arctan2(end[:, 1], end[:, 0])) % 360
    np.testing.assert_allclose(angles, np.arange(8) * 45.0, atol=0.5)


def test_lqr_follows_moving_targets_without_noise(lqr_eval_nf):
    res = lqr_eval_nf["moving"]
    # a constant lag behind the circling target (no feed-forward of the centripetal acceleration)
    assert np.all(np.asarray(res.traj.distance[:, -50:]) < 0.05)


def test_lqr_paper_example_minimal_overshoot(lqr, nf_params, jit_rollout):
    """Appendix: from [-0.5, 0.5, 0, 0] to [0.5, -0.5, 0, 0] velocity rises at the maximum rate,
    plateaus at v_max, declines, with minimal overshoot."""
    controller, K = lqr
    state = plane.init_state(jnp.array([-0.5, 0.5]), tg.stationary(jnp.array([0.5, -0.5])))
    traj = jit_rollout(KEY, controller, K, nf_params, state)
    pos, vel, acc = (np.asarray(x) for x in (traj.pos, traj.vel, traj.acc))
    np.testing.assert_allclose(pos[-1], [0.5, -0.5], atol=1e-3)
    assert pos[:, 0].max() - 0.5 < 0.01 and -0.5 - pos[:, 1].min() < 0.01
    np.testing.assert_allclose(acc[1], [5.0, -5.0])  # maximum rate first
    assert np.sum(np.abs(vel[:, 0]) >= 1.0 - 1e-6) >= 10  # plateau at v_max


def test_lqr_J_reproducible_and_key_independent_without_noise(lqr, nf_params, lqr_eval_nf):
    controller, K = lqr
    again = ev.evaluate_both(KEY, controller, K, nf_params)
    other = ev.evaluate_both(jax.random.PRNGKey(12345), controller, K, nf_params)
    for cond in ("stationary", "moving"):
        ref = lqr_eval_nf[cond]
        np.testing.assert_allclose(again[cond].J, ref.J, atol=1e-6, rtol=0)
        np.testing.assert_allclose(other[cond].J, ref.J, atol=1e-6, rtol=0)
        np.testing.assert_allclose(other[cond].J_per_target, ref.J_per_target, atol=1e-6, rtol=0)


def test_lqr_noise_free_J_symmetric_over_targets(lqr_eval_nf):
    """The task is symmetric under 90-degree rotations: targets 0, 2, 4, 6 and 1, 3, 5, 7."""
    for cond in ("stationary", "moving"):
        J = np.asarray(lqr_eval_nf[cond].J_per_target)
        np.testing.assert_allclose(J[0::2], J[0], rtol=1e-4)
        np.testing.assert_allclose(J[1::2], J[1], rtol=1e-4)


def test_lqr_noisy_J_same_key_equal_other_key_differs(lqr, params, lqr_eval_noisy, lqr_eval_nf):
    controller, K = lqr
    again = ev.evaluate_both(KEY, controller, K, params)
    other = ev.evaluate_both(jax.random.PRNGKey(1), controller, K, params)
    for cond in ("stationary", "moving"):
        np.testing.assert_array_equal(again[cond].J_per_target, lqr_eval_noisy[cond].J_per_target)
        assert not np.allclose(other[cond].J_per_target, lqr_eval_noisy[cond].J_per_target, rtol=0, atol=1e-6)
        # the paper's small noise costs a little, never a lot
        assert abs(float(lqr_eval_noisy[cond].J) - float(lqr_eval_nf[cond].J)) < 0.1


def test_lqr_J_grows_with_rotation(lqr_sweep_nf):
    gammas, sweep = lqr_sweep_nf
    J = {
        float(g): (float(s), float(m)) for g, s, m in zip(gammas, sweep["stationary"].mean(1), sweep["moving"].mean(1))
    }
    for k in (0, 1):  # stationary, moving
        assert J[90.0][k] > J[60.0][k] > J[0.0][k]
        assert J[-90.0][k] > J[-60.0][k] > J[0.0][k]
        assert J[90.0][k] > 2 * J[0.0][k]  # around 90 degrees the task fails


def test_lqr_J_values_in_the_expected_range(lqr_eval_nf):
    """The LQR's noise-free J: about 0.35 (stationary) and 0.40 (moving) for T = 200, dt = 0.02.
    Guards against silent changes of the task, the cost or the controller."""
    np.testing.assert_allclose(float(lqr_eval_nf["stationary"].J), 0.35447, atol=2e-4)
    np.testing.assert_allclose(float(lqr_eval_nf["moving"].J), 0.40186, atol=2e-4)
