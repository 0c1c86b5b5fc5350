"""Algorithms 2 and 3 as loss functions: rollout offsets, windows, the teacher-forced pass,
the one-step loss and the imagined loss whose gradient reaches pi only through upsilon."""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp import algorithms as alg
from jaxtp.config import TrainConfig, preset
from jaxtp.losses import gaussian_nll
from jaxtp.memory import Episodes
from jaxtp.models import TransitionModel
from jaxtp.train import init_train_state

# A short-episode tiny config: the functions under test do not care about T, compiling does not either.
CFG = preset("tiny", episode_steps=40, warmup_steps=10, unroll_steps=5, ar_horizon=20)
B = 3

# Jitted once per module (cfg static): eager scans would compile at every call.
IMAGINED_GRAD = jax.jit(jax.value_and_grad(alg.imagined_loss), static_argnums=2)


def IMAGINED(*args):  # the loss alone, from the same compiled program
    return IMAGINED_GRAD(*args)[0]


TRANSITION_LOSS = jax.jit(alg.transition_loss, static_argnums=1)
AR_MSE = jax.jit(alg.autoregressive_mse, static_argnums=(1, 3, 4))


def norm(tree) -> float:
    return float(jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree.leaves(tree))))


def random_episodes(key, n=B, T=CFG.episode_steps) -> Episodes:
    k1, k2, k3 = jax.random.split(key, 3)
    obs = jnp.cumsum(0.02 * jax.random.normal(k1, (n, T + 1, 4)), axis=1)
    return Episodes(
        obs=obs,
        target=jax.random.uniform(k2, (n, T + 1, 4), minval=-0.7, maxval=0.7),
        action=jax.random.uniform(k3, (n, T, 2), minval=-1, maxval=1),
    )


@pytest.fixture(scope="module")
def state():
    return init_train_state(CFG, jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def eps():
    return random_episodes(jax.random.PRNGKey(1))


# ------------------------------------------------------------------------------------------
# Rollout offsets and windows


def test_paper_rollout_offsets():
    cfg = TrainConfig()  # T = 200, w = 30, r = 20
    assert (cfg.episode_steps, cfg.warmup_steps, cfg.unroll_steps) == (200, 30, 20)
    assert cfg.rollout_starts == (0, 30, 60, 90, 120, 150)  # floor(200 / 30) = 6 rollouts
    starts = alg.rollout_starts(cfg, jax.random.PRNGKey(0), 4)
    chex.assert_shape(starts, (4, 6))
    np.testing.assert_array_equal(starts, np.tile([0, 30, 60, 90, 120, 150], (4, 1)))
    # Offsets whose w + r steps would run past T are dropped: T = 100, w = 30, r = 20 -> 0, 30
    # (k = 2 would need steps 60..110).
    assert dataclasses.replace(cfg, episode_steps=100, ar_horizon=50).rollout_starts == (0, 30)
    assert dataclasses.replace(cfg, episode_steps=110, ar_horizon=50).rollout_starts == (0, 30, 60)


def test_random_rollout_offsets_stay_inside_the_episode():
    cfg = dataclasses.replace(TrainConfig(), policy_rollouts=3)
    starts = np.asarray(alg.rollout_starts(cfg, jax.random.PRNGKey(0), 500))
    chex.assert_shape(starts, (500, 3))
    hi = cfg.episode_steps - cfg.warmup_steps - cfg.unroll_steps  # last valid offset: 150
    assert starts.min() == 0 and starts.max() == hi
    assert len(np.unique(starts)) > 100


def test_windows_cut_exactly_the_right_steps(eps):
    starts = jnp.asarray([[0, 7, 20], [3, 3, 25], [1, 14, 0]], jnp.int32)  # [B, R]
    L = 12
    win = alg.windows(eps, starts, L)
    chex.assert_shape(win.obs, (B * 3, L + 1, 4))
    chex.assert_shape(win.target, (B * 3, L + 1, 4))
    chex.assert_shape(win.action, (B * 3, L, 2))
    for b in range(B):
        for r in range(3):
            s, i = int(starts[b, r]), b * 3 + r  # episode-major order
            np.testing.assert_array_equal(win.obs[i], eps.obs[b, s : s + L + 1])
            np.testing.assert_array_equal(win.target[i], eps.target[b, s : s + L + 1])
            np.testing.assert_array_equal(win.action[i], eps.action[b, s : s + L])


def test_windows_at_the_paper_offsets_reach_the_last_step():
    cfg = TrainConfig()
    e = random_episodes(jax.random.PRNGKey(2), n=2, T=200)
    starts = alg.rollout_starts(cfg, jax.random.PRNGKey(0), 2)
    win = alg.windows(e, starts, cfg.warmup_steps + cfg.unroll_steps)
    chex.assert_shape(win.obs, (12, 51, 4))
    np.testing.assert_array_equal(win.obs[5], e.obs[0, 150:201])  # the last window ends at y_T
    np.testing.assert_array_equal(win.action[11], e.action[1, 150:200])


# ------------------------------------------------------------------------------------------
# Teacher forcing and Algorithm 2's loss


def test_teacher_forced_equals_step_by_step(state, eps):
    model = alg.transition_model(CFG)
    ys, us = jnp.swapaxes(eps.obs[:, :-1], 0, 1), jnp.swapaxes(eps.action, 0, 1)
    h_last, mu, logvar = alg.teacher_forced(model, state.transition_params, ys, us)
    L = ys.shape[0]
    chex.assert_shape(h_last, (B, CFG.transition_hidden))
    chex.assert_shape([mu, logvar], (L, B, 4))
    h = model.initialize_carry((B,))
    v = {"params": state.transition_params}
    for t in (0, 1, 2):
        h, (mu_t, lv_t) = model.apply(v, h, ys[t], us[t])
        np.testing.assert_allclose(mu[t], np.asarray(mu_t), atol=1e-6)
        np.testing.assert_allclose(logvar[t], np.asarray(lv_t), atol=1e-5)
    # warm_up gives the teacher-forced pass's last state and prediction
    hw, muw, lvw = alg.warm_up(model, state.transition_params, ys[:10], us[:10])
    _, mu10, lv10 = alg.teacher_forced(model, state.transition_params, ys[:10], us[:10])
    chex.assert_shape([muw, lvw], (B, 4))
    np.testing.assert_allclose(muw, mu10[-1], atol=1e-6)
    np.testing.assert_allclose(lvw, lv10[-1], atol=1e-5)


def test_transition_loss_is_the_one_step_nll_and_mse(state, eps):
    loss, mse = TRANSITION_LOSS(state.transition_params, CFG, eps, jax.random.PRNGKey(0))
    model = alg.transition_model(CFG)
    ys, us = jnp.swapaxes(eps.obs[:, :-1], 0, 1), jnp.swapaxes(eps.action, 0, 1)
    y_next = jnp.swapaxes(eps.obs[:, 1:], 0, 1)
    _, mu, logvar = alg.teacher_forced(model, state.transition_params, ys, us)
    np.testing.assert_allclose(loss, gaussian_nll(ys + mu, logvar, y_next, CFG.nll_eps), rtol=1e-5)
    np.testing.assert_allclose(mse, jnp.mean((ys + mu - y_next) ** 2), rtol=1e-5)
    one_step, _, _ = AR_MSE(state.transition_params, CFG, eps, 10, 20)
    np.testing.assert_allclose(one_step, mse, rtol=1e-5)


@pytest.mark.slow  # its own compile; keeps the fast set small
def test_transition_loss_with_windows_uses_one_window_per_episode(state, eps):
    cfg = dataclasses.replace(CFG, transition_window=8)
    loss, mse = TRANSITION_LOSS(state.transition_params, cfg, eps, jax.random.PRNGKey(3))
    # the same windows, cut by hand with the key's starts
    starts = jax.random.randint(jax.random.PRNGKey(3), (B, 1), 0, CFG.episode_steps - 8 + 1)
    win = alg.windows(eps, starts, 8)
    loss0, mse0 = TRANSITION_LOSS(state.transition_params, CFG, win, jax.random.PRNGKey(0))
    np.testing.assert_allclose(loss, loss0, rtol=1e-6)
    np.testing.assert_allclose(mse, mse0, rtol=1e-6)


def test_autoregressive_mse_shapes_and_feedback(state, eps):
    one, ar, preds = AR_MSE(state.transition_params, CFG, eps, 10, 20)
    chex.assert_shape(preds, (20, B, 4))
    chex.assert_rank([one, ar], 0)
    truth = jnp.swapaxes(eps.obs[:, 10:30], 0, 1)
    np.testing.assert_allclose(ar, jnp.mean((preds - truth) ** 2), rtol=1e-5)


# ------------------------------------------------------------------------------------------
# Algorithm 3's loss


def _zero_action_inputs(tparams):
    """upsilon with its action inputs cut: ``[y, u]`` rows 4, 5 of every input kernel zeroed."""
    cell = dict(tparams["cell"])
    for name in list(cell):
        if name.startswith("input_kernel"):
            cell[name] = cell[name].at[4:].set(0.0)
    return {**tparams, "cell": cell}


def test_imagined_loss_gradient_reaches_pi_through_upsilon(state, eps):
    key = jax.random.PRNGKey(4)
    loss, g = IMAGINED_GRAD(state.policy_params, state.transition_params, CFG, eps, key)
    assert np.isfinite(float(loss)) and float(loss) > 0
    gnorm = norm(g)
    assert gnorm > 1e-6
    assert all(float(jnp.abs(leaf).max()) > 0 for leaf in jax.tree.leaves(g))  # every policy leaf
    # pi acts on the world only through upsilon: cut upsilon's action input and the gradient vanishes.
    cut = _zero_action_inputs(state.transition_params)
    g_cut = IMAGINED_GRAD(state.policy_params, cut, CFG, eps, key)[1]
    assert norm(g_cut) == 0.0


def test_imagined_loss_depends_on_the_policy_and_the_key(state, eps):
    key = jax.random.PRNGKey(5)
    base = float(IMAGINED(state.policy_params, state.transition_params, CFG, eps, key))
    other = jax.tree.map(lambda p: p * 1.5, state.policy_params)
    assert float(IMAGINED(other, state.transition_params, CFG, eps, key)) != base
    assert float(IMAGINED(state.policy_params, state.transition_params, CFG, eps, jax.random.PRNGKey(6))) != base
    same = float(IMAGINED(state.policy_params, state.transition_params, CFG, eps, key))
    assert same == base


@pytest.mark.slow  # its own compile; keeps the fast set small
def test_imagined_loss_deterministic_imagination_and_gru_policy(eps):
    cfg = dataclasses.replace(CFG, imagine_sample_transition=False, imagine_sample_policy=False, policy_arch="gru")
    st = init_train_state(cfg, jax.random.PRNGKey(0))
    l1, g = IMAGINED_GRAD(st.policy_params, st.transition_params, cfg, eps, jax.random.PRNGKey(1))
    # with means everywhere and the paper's fixed offsets the key plays no role
    l2 = IMAGINED(st.policy_params, st.transition_params, cfg, eps, jax.random.PRNGKey(2))
    np.testing.assert_allclose(l1, l2, rtol=1e-6)
    assert norm(g) > 1e-6
    # the recurrent policy's own GRU gets a gradient as well
    assert float(jnp.abs(g["FusedGRUCell_0"]["hidden_kernel_z"]).max()) > 0


def test_transition_model_factory_follows_the_config():
    m = alg.transition_model(dataclasses.replace(CFG, delta_scale=0.1, matmul_dtype="bfloat16"))
    assert isinstance(m, TransitionModel)
    assert m.hidden == CFG.transition_hidden and m.delta_scale == 0.1 and m.dtype == jnp.bfloat16
