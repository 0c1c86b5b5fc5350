"""The paper's two losses against values computed by hand (numpy)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp.losses import POSITION_GAIN, gaussian_nll, policy_loss, target_gain


def test_gaussian_nll_hand_value():
    mean = np.array([[0.1, -0.2, 0.3, 0.0], [1.0, 0.5, -0.5, 0.2]], np.float32)
    target = np.array([[0.0, 0.0, 0.1, 0.1], [0.8, 0.5, -0.4, 0.0]], np.float32)
    logvar = np.array([[0.0, -1.0, -2.0, -3.0], [-4.0, 1.0, -0.5, -2.5]], np.float32)
    # By hand: s = exp(logvar) (all far above eps), 1/2 mean(log s + d^2 / s).
    d2 = (mean.astype(np.float64) - target) ** 2
    s = np.exp(logvar.astype(np.float64))
    expected = 0.5 * np.mean(logvar + d2 / s)
    got = float(gaussian_nll(mean, logvar, target, eps=1e-6))
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    # One entry spelled out: log(e^-1) + 0.04 / e^-1 = -1 + 0.04 e.
    one = float(gaussian_nll(mean[:1, 1:2], logvar[:1, 1:2], target[:1, 1:2]))
    np.testing.assert_allclose(one, 0.5 * (-1.0 + 0.04 * np.e), rtol=1e-6)


def test_gaussian_nll_eps_floor_for_tiny_variance():
    eps = 1e-3
    mean = np.array([0.0, 0.02, 0.5], np.float32)
    target = np.array([0.01, 0.0, 0.4], np.float32)
    logvar = np.array([-30.0, -12.0, -1.0], np.float32)  # variances 9e-14, 6e-6 (both < eps), 0.37
    var = np.maximum(np.exp(logvar.astype(np.float64)), eps)
    assert var[0] == eps and var[1] == eps and var[2] > eps
    expected = 0.5 * np.mean(np.log(var) + (mean.astype(np.float64) - target) ** 2 / var)
    np.testing.assert_allclose(float(gaussian_nll(mean, logvar, target, eps)), expected, rtol=1e-6)
    # Without the floor the value would be far larger (0.01^2 / 9e-14 ~ 1e9).
    unfloored = 0.5 * np.mean(logvar + (mean - target) ** 2 / np.exp(logvar.astype(np.float64)))
    assert unfloored > 1e8
    # Below the floor the loss no longer depends on the variance.
    g = jax.grad(lambda lv: gaussian_nll(mean, lv, target, eps))(jnp.asarray(logvar))
    assert float(g[0]) == 0.0 and float(g[1]) == 0.0 and float(g[2]) != 0.0


def test_gaussian_nll_is_minimised_at_the_true_variance():
    """For a fixed error d, ``log s + d^2 / s`` is smallest at ``s = d^2``."""
    d = 0.3
    lvs = jnp.linspace(-6.0, 2.0, 801)
    vals = jax.vmap(lambda lv: gaussian_nll(jnp.zeros(1), jnp.full(1, lv), jnp.full(1, d)))(lvs)
    best = float(lvs[int(jnp.argmin(vals))])
    np.testing.assert_allclose(best, np.log(d * d), atol=0.02)


def test_policy_loss_gain_is_positions_only():
    assert tuple(POSITION_GAIN) == (1.0, 1.0, 0.0, 0.0)


def test_policy_loss_hand_value():
    x = np.array(
        [[[0.1, 0.2, 5.0, -3.0], [0.0, -0.4, 1.0, 1.0]], [[0.5, 0.5, 0.0, 0.0], [1.0, 0.0, -2.0, 7.0]]], np.float32
    )
    tgt = np.array(
        [[[0.0, 0.0, 0.0, 0.0], [0.3, 0.0, 0.0, 0.0]], [[0.5, -0.5, 9.0, 9.0], [0.0, 0.0, 0.0, 0.0]]], np.float32
    )
    # sum over positions of squared error, per (step, episode): 0.05, 0.25, 1.0, 1.0 -> mean 0.575
    np.testing.assert_allclose(float(policy_loss(x, tgt)), 0.575, rtol=1e-6)


def test_policy_loss_ignores_velocities_but_not_positions():
    key = jax.random.PRNGKey(0)
    x = jax.random.normal(key, (20, 8, 4))
    tgt = jax.random.normal(jax.random.fold_in(key, 1), (20, 8, 4))
    base = float(policy_loss(x, tgt))
    # Changing velocity components (of the state or of the target) changes nothing.
    x_v = x.at[..., 2:].add(jax.random.normal(jax.random.fold_in(key, 2), (20, 8, 2)) * 10)
    tgt_v = tgt.at[..., 2:].set(-3.0)
    assert float(policy_loss(x_v, tgt)) == base
    assert float(policy_loss(x, tgt_v)) == base
    # Changing positions does, by the hand-computed amount: shift x1 of one entry by delta.
    delta = 0.5
    x_p = x.at[3, 2, 0].add(delta)
    e = float(x[3, 2, 0] - tgt[3, 2, 0])
    expected = base + ((e + delta) ** 2 - e**2) / (20 * 8)
    np.testing.assert_allclose(float(policy_loss(x_p, tgt)), expected, rtol=1e-5)
    # And the gradient has no velocity part.
    g = jax.grad(policy_loss)(x, tgt)
    assert float(jnp.abs(g[..., 2:]).max()) == 0.0
    np.testing.assert_allclose(g[..., :2], 2 * (x - tgt)[..., :2] / (20 * 8), rtol=1e-5)


@pytest.mark.parametrize("gain", [(1.0, 1.0, 1.0, 1.0), (2.0, 0.0, 0.0, 0.0)])
def test_policy_loss_other_gains(gain):
    x = np.array([[1.0, 2.0, 3.0, 4.0]], np.float32)
    tgt = np.zeros((1, 4), np.float32)
    expected = float(np.sum(np.asarray(gain) * x[0] ** 2))
    np.testing.assert_allclose(float(policy_loss(x, tgt, gain)), expected, rtol=1e-6)


def test_policy_loss_with_a_velocity_gain_adds_the_weighted_velocity_error():
    x = np.array([[[0.1, 0.2, 0.5, -0.3]], [[0.0, 0.0, 1.0, 2.0]]], np.float32)  # [2, 1, 4]
    tgt = np.array([[[0.0, 0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0, 1.0]]], np.float32)
    # positions: 0.05 and 0; velocities: 0.34 and 2.0, weighted by 0.1 -> (0.084 + 0.2) / 2
    np.testing.assert_allclose(float(policy_loss(x, tgt, target_gain(0.1))), 0.142, rtol=1e-6)
    assert target_gain() == POSITION_GAIN
