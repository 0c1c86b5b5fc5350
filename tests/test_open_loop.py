"""The Adam open-loop optimizer (jaxtp.baselines.open_loop, an achieved J, not a bound): a plan-playing
Controller, and plans optimized through the true noise-free dynamics that beat the LQR inside the control box."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp import evaluate as ev
from jaxtp.baselines import open_loop as ol
from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.rollout import cost_J

STEPS = 120  # Adam steps: enough to beat the LQR clearly, small enough for a fast test


@pytest.fixture(scope="module")
def stationary_plans(nf_params):
    """Plans optimized for the 8 stationary evaluation episodes at gamma = 0."""
    return jax.device_get(ol.optimize_episodes(nf_params, ev.eval_states(False), n_steps=STEPS))


def test_controller_plays_the_plan_and_repeats_the_last_action(jit_rollout, nf_params):
    T = nf_params.episode_steps
    plan = jnp.stack([jnp.linspace(-1.5, 1.5, T), jnp.cos(jnp.arange(T) / 10.0)], -1)
    ctrl = ol.OpenLoopController(u_max=1.0)
    state = plane.init_state(jnp.zeros(2), tg.stationary(jnp.array([0.3, -0.2])))
    traj = jax.device_get(jit_rollout(jax.random.PRNGKey(0), ctrl, plan, nf_params, state))
    np.testing.assert_allclose(traj.action, np.clip(np.asarray(plan), -1, 1), atol=1e-7)
    assert int(ctrl.init_carry(plan)) == 0
    action, carry = ctrl.act(plan, jnp.int32(T + 7), jnp.zeros(4), jnp.zeros(4), jax.random.PRNGKey(0))
    np.testing.assert_allclose(action, np.clip(np.asarray(plan[-1]), -1, 1))
    assert int(carry) == T + 8


def test_plan_actions_stay_strictly_inside_the_box():
    z = jnp.array([[-1e6, 0.0], [3.0, 1e6]])
    u = ol.plan_actions(z, 0.5)
    assert np.all(np.abs(np.asarray(u)) <= 0.5)
    np.testing.assert_allclose(u[0, 1], 0.0)


def test_optimized_plans_beat_the_lqr_on_stationary_targets(stationary_plans, lqr_eval_nf):
    lqr_J = np.asarray(lqr_eval_nf["stationary"].J_per_target)
    J = np.asarray(stationary_plans.J)
    assert J.shape == (8,) and np.all(np.isfinite(J))
    assert J.mean() < 0.98 * lqr_J.mean(), (J.mean(), lqr_J.mean())
    assert np.all(J <= lqr_J * 1.001), (J, lqr_J)  # warm-started from the LQR: never worse per episode
    # The optimization made progress from its start (the LQR's own actions).
    curve = np.asarray(stationary_plans.J_curve)
    assert curve.shape == (STEPS, 8)
    np.testing.assert_allclose(curve[0], lqr_J, rtol=0.02)


def test_optimized_actions_respect_u_max_and_use_it(stationary_plans, nf_params):
    a = np.asarray(stationary_plans.actions)
    assert a.shape == (8, nf_params.episode_steps, 2)
    assert np.all(np.abs(a) <= nf_params.u_max)
    assert np.abs(a).max() > 0.9 * nf_params.u_max  # a good plan saturates the control


def test_replaying_the_plans_reproduces_their_J(stationary_plans, nf_params):
    traj = jax.device_get(ol.play_plans(jax.random.PRNGKey(3), jnp.asarray(stationary_plans.actions), nf_params, False))
    np.testing.assert_allclose(np.asarray(cost_J(traj, nf_params.dt)), stationary_plans.J, rtol=1e-4)
    assert np.all(np.abs(traj.action) <= nf_params.u_max)


def test_sweep_optimizes_per_gamma_so_rotations_do_not_defeat_it(params, lqr_sweep_nf):
    """The oracle knows gamma: at +-90 degrees its J stays near its gamma = 0 value while the
    LQR's grows several-fold; the sweep has gamma_sweep's layout."""
    gammas, lqr = lqr_sweep_nf  # (-90, -60, 0, 60, 90)
    lb = jax.device_get(ol.optimize_sweep(params, gammas, n_steps=40))
    assert lb["stationary"].shape == lb["moving"].shape == (len(gammas), 8)
    lb_mean = {c: np.asarray(lb[c]).mean(-1) for c in ("stationary", "moving")}
    lqr_mean = {c: np.asarray(lqr[c]).mean(-1) for c in ("stationary", "moving")}
    i0, i90 = list(np.asarray(gammas)).index(0.0), list(np.asarray(gammas)).index(90.0)
    for c in ("stationary", "moving"):
        assert np.all(lb_mean[c] <= lqr_mean[c] * 1.001), (c, lb_mean[c], lqr_mean[c])
        assert lb_mean[c][i90] < 1.2 * lb_mean[c][i0]
        assert lqr_mean[c][i90] > 2.0 * lb_mean[c][i90]


@pytest.mark.parametrize("n_steps, lr", [(0, 0.05), (-3, 0.05), (True, 0.05), (10, 0.0), (10, -1.0)])
def test_bad_optimizer_settings_are_refused(nf_params, n_steps, lr):
    with pytest.raises(ValueError):
        ol.optimize_eval_task(nf_params, n_steps=n_steps, lr=lr)
    with pytest.raises(ValueError):
        ol.refine_plans(nf_params, ev.eval_states(False), jnp.zeros((8, nf_params.episode_steps, 2)), n_steps, lr)
