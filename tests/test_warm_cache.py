"""Algorithm 3's per-iteration warm-up cache: the loss with cached warm-ups is bit for bit the
loss without, for each dtype, on a partly filled ring buffer."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp import algorithms as alg
from jaxtp import memory as mem
from jaxtp import warm_cache
from jaxtp.config import preset
from jaxtp.train import init_train_state

CFG = preset("tiny", episode_steps=40, warmup_steps=10, unroll_steps=5, ar_horizon=20, memory_size=12)


def _memory(cfg, n_stored):
    m = mem.init_memory(cfg.memory_size, cfg.episode_steps)
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(1), 3)
    T = cfg.episode_steps
    eps = mem.Episodes(
        obs=jnp.cumsum(0.03 * jax.random.normal(k1, (n_stored, T + 1, 4)), axis=1),
        target=jax.random.uniform(k2, (n_stored, T + 1, 4), minval=-0.7, maxval=0.7),
        action=jax.random.uniform(k3, (n_stored, T, 2), minval=-1, maxval=1),
    )
    return mem.add(m, eps)


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_cached_warm_ups_give_exactly_the_loss_without(dtype):
    cfg = dataclasses.replace(CFG, matmul_dtype=dtype)
    st = init_train_state(cfg, jax.random.PRNGKey(0))
    memory = _memory(cfg, 9)  # 9 of 12 slots filled: the empty ones are computed, never drawn
    idx = mem.sample_indices(jax.random.PRNGKey(2), memory, 16)
    assert int(idx.max()) < 9
    episodes = jax.tree.map(lambda buf: buf[idx], memory.data)

    @jax.jit
    def both(pp, tp, key):
        cache = warm_cache.compute(cfg, tp, memory)
        loss = lambda warm: alg.imagined_loss(pp, tp, cfg, episodes, key, warm)  # noqa: E731
        return loss(None), loss(warm_cache.gather(cache, idx)), cache

    for k in range(3):  # several keys: different noise, same warm-ups
        inline, cached, cache = both(st.policy_params, st.transition_params, jax.random.PRNGKey(10 + k))
        assert float(inline) == float(cached), (k, float(inline), float(cached))
    R = len(cfg.rollout_starts)
    assert cache[0].shape == (cfg.memory_size, R, cfg.transition_hidden)
    assert cache[1].shape == cache[2].shape == (cfg.memory_size, R, 4)


def test_sample_draws_the_slots_of_sample_indices():
    memory = _memory(CFG, 9)
    key = jax.random.PRNGKey(3)
    idx = mem.sample_indices(key, memory, 7)
    for a, b in zip(jax.tree.leaves(mem.sample(key, memory, 7)), jax.tree.leaves(memory.data)):
        np.testing.assert_array_equal(a, b[idx])


def test_the_cache_applies_to_the_fixed_offsets_only():
    assert warm_cache.applies(CFG)
    assert not warm_cache.applies(dataclasses.replace(CFG, policy_rollouts=2))
