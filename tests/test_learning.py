"""Learning with small budgets (issue #3): upsilon learns the dynamics (Algorithm 2), the
policy learns to reach targets (Algorithm 1 with a tiny budget), and the ``quick`` preset
comes within 20 % of the LQR on stationary targets (the mean of 3 seeds).

The policy tests are marked ``slow``; the quick-preset test takes several minutes.
"""

from __future__ import annotations

import functools
import json

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import OpenLoop

from jaxtp import algorithms as alg
from jaxtp import memory as mem
from jaxtp.config import preset
from jaxtp.envs import plane
from jaxtp.evaluate import evaluate, evaluation_key
from jaxtp.rollout import rollout
from jaxtp.run.runner import run_training
from jaxtp.train import init_train_state, make_train, play_episodes, update_transition

# The smallest, fastest change to the `tiny` preset found to learn (its own values do not: after
# its 6 iterations the policy drives into a wall, J ~ 5.3 against 2.8 for doing nothing).
# Upsilon must first learn that an action reaches the velocity one step later (the GRU has to
# remember u_{t-1}); with batches of 16 episodes and 32 hidden units it does not within a few
# hundred updates, so pi gets no useful gradient. Seed 0 reaches J ~ 0.73 after 40 iterations
# (about 40 s here); of seeds 0-4, seed 3 does not learn within 40 iterations (J ~ 3.8).
TINY_LEARNS = dict(
    iterations=40,
    policy_delay=8,
    transition_hidden=64,
    policy_hidden=64,
    transition_batch_size=64,
    policy_batch_size=64,
    transition_batches=10,
    policy_batches=10,
    transition_lr=2e-3,
    policy_lr=5e-4,
)


def zero_action_J(cfg, key) -> float:
    """J of the policy that never acts, on the same 8 stationary evaluation episodes."""
    T = cfg.episode_steps
    env = cfg.env_params().replace(rotation_deg=0.0)
    return float(evaluate(key, OpenLoop(), jnp.zeros((T, 2)), env, False).J)


# ------------------------------------------------------------------------------------------
# Algorithm 2


def held_action_episodes(cfg, key, n: int = 10, hold: int = 20) -> mem.Episodes:
    """Episodes from random starts and targets under random actions held for ``hold`` steps."""
    env = cfg.env_params()
    k_u, k_reset, k_roll = jax.random.split(key, 3)
    T = cfg.episode_steps
    u = jax.random.uniform(k_u, (n, T // hold, 1, 2), minval=-0.6, maxval=0.6)
    u = jnp.broadcast_to(u, (n, T // hold, hold, 2)).reshape(n, T, 2)
    _, states = jax.vmap(plane.reset, in_axes=(0, None))(jax.random.split(k_reset, n), env)
    traj = jax.vmap(rollout, in_axes=(0, None, 0, None, 0))(jax.random.split(k_roll, n), OpenLoop(), u, env, states)
    return mem.Episodes(obs=traj.obs, target=traj.target, action=traj.action)


ALG2_CFG = preset("tiny")
HELD = jax.jit(functools.partial(held_action_episodes, ALG2_CFG))
PLAY = jax.jit(play_episodes, static_argnums=0)
UPDATE_T = jax.jit(update_transition, static_argnums=0)


@jax.jit
def one_step_mse_per_dim(transition_params, episodes):
    model = alg.transition_model(ALG2_CFG)
    ys, us = jnp.swapaxes(episodes.obs[:, :-1], 0, 1), jnp.swapaxes(episodes.action, 0, 1)
    y_next = jnp.swapaxes(episodes.obs[:, 1:], 0, 1)
    _, mu, _ = alg.teacher_forced(model, transition_params, ys, us)
    return jnp.mean((ys + mu - y_next) ** 2, axis=(0, 1))


def train_transition(cfg, state, make_batch, rounds: int):
    """Algorithm 2 as Algorithm 1 runs it: each round adds E new episodes, then one call."""
    for i in range(rounds):
        state = state.replace(memory=mem.add(state.memory, make_batch(jax.random.PRNGKey(1 + i))))
        state, _ = UPDATE_T(cfg, state, jax.random.PRNGKey(1000 + i))
    return state


@pytest.mark.slow
def test_algorithm_2_lowers_one_step_mse_tenfold():
    """60 calls of Algorithm 2 (8 Adam steps of 16 episodes each, 10 fresh episodes before each;
    a few seconds) cut upsilon's one-step prediction MSE on held-out episodes by at least 10x
    (13-15x for init seeds 0, 1, 2)."""
    cfg = ALG2_CFG
    st = init_train_state(cfg, jax.random.PRNGKey(0))
    held_out = HELD(jax.random.PRNGKey(99))
    before = np.asarray(one_step_mse_per_dim(st.transition_params, held_out))
    st = train_transition(cfg, st, HELD, rounds=60)
    after = np.asarray(one_step_mse_per_dim(st.transition_params, held_out))
    one_step = float(alg.autoregressive_mse(st.transition_params, cfg, held_out, cfg.warmup_steps, 20)[0])
    np.testing.assert_allclose(one_step, after.mean(), rtol=1e-5)  # the library's own one-step MSE
    assert after.mean() * 10 <= before.mean(), (before, after)
    assert np.all(after * 4 <= before), (before, after)  # positions and velocities both learned


@pytest.mark.slow
def test_algorithm_2_on_played_episodes_learns_positions_fast():
    """With the untrained policy's episodes (i.i.d. noisy actions) the position part of the
    one-step error falls 5x (7-79x for init seeds 0, 1, 2) within 40 calls; the velocity part,
    which needs the action of the previous step, barely moves at this budget (1.0-1.3x; not
    required here)."""
    cfg = ALG2_CFG
    st = init_train_state(cfg, jax.random.PRNGKey(0))
    play = functools.partial(PLAY, cfg, st.policy_params)
    held_out = play(jax.random.PRNGKey(99))
    before = np.asarray(one_step_mse_per_dim(st.transition_params, held_out))
    st = train_transition(cfg, st, play, rounds=40)
    after = np.asarray(one_step_mse_per_dim(st.transition_params, held_out))
    assert np.all(after[:2] * 5 <= before[:2]), (before, after)
    assert after.mean() < before.mean()


# ------------------------------------------------------------------------------------------
# Algorithm 1: the policy learns


@pytest.mark.slow
def test_tiny_budget_policy_beats_doing_nothing():
    cfg = preset("tiny", **TINY_LEARNS)
    key = jax.random.PRNGKey(cfg.seed)
    state, metrics = jax.jit(make_train(cfg))(key)
    J = np.asarray(metrics["J_stationary"])
    J0 = zero_action_J(cfg, evaluation_key(state))  # the same evaluation episodes (noise)
    np.testing.assert_allclose(J0, cfg.dt * cfg.episode_steps * 0.7, rtol=0.02)  # ~2.8
    print(
        f"tiny-learns: J_stationary {J[-1]:.4f} (untrained {J[cfg.policy_delay - 1]:.4f}, doing nothing {J0:.4f}), "
        f"J_moving {float(np.asarray(metrics['J_moving'])[-1]):.4f}"
    )
    assert np.isnan(np.asarray(metrics["policy_loss"])[: cfg.policy_delay]).all()
    assert J[-1] < 0.5 * J0, f"J after {cfg.iterations} iterations {J[-1]:.3f}, doing nothing {J0:.3f}"
    assert J[-1] < 0.5 * J[cfg.policy_delay - 1]  # and much better than the untrained policy
    assert float(np.asarray(metrics["J_moving"])[-1]) < J0


# ------------------------------------------------------------------------------------------
# The quick preset against the LQR


@pytest.mark.slow
def test_quick_preset_within_20_percent_of_lqr_on_stationary_targets(tmp_path):
    """Over 3 seeds (one vmapped run): single seeds vary (ratios 0.97-1.31 over seeds 0-3 here),
    and a seed's result changes with the CPU's floating-point kernels, so the claim is the mean's."""
    cfg = preset("quick", targets="stationary")
    final = run_training(cfg, tmp_path / "quick", n_seeds=3)
    assert final == json.loads((tmp_path / "quick" / "final.json").read_text())
    ratios = np.array([s["J_stationary"] / s["lqr_J_stationary"] for s in final["per_seed"]])
    chex.assert_shape(ratios, (3,))
    print(
        f"quick, 3 seeds: J_stationary / LQR {np.round(ratios, 3).tolist()}, mean {ratios.mean():.3f}; "
        f"J_moving {final['J_moving']:.4f}, LQR {final['lqr_J_moving']:.4f}; wall {final['wall_s']:.0f} s"
    )
    assert ratios.mean() <= 1.2, final
    assert ratios.max() <= 2.0, final  # no seed failed to learn (doing nothing costs ~8x the LQR)
