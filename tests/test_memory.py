"""The episode ring buffer: shapes, wrap-around keeping the newest episodes, and sampling of
stored episodes only."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp import memory as mem

T = 3


def episodes(ids) -> mem.Episodes:
    """Episodes whose every entry encodes the episode id (and the field, step, dimension)."""
    ids = jnp.asarray(ids, jnp.float32)[:, None, None]
    steps = jnp.arange(T + 1, dtype=jnp.float32)[None, :, None]
    return mem.Episodes(
        obs=ids + 0.01 * steps + 0.001 * jnp.arange(4.0),
        target=jnp.broadcast_to(-ids - 0.01 * steps, (ids.shape[0], T + 1, 4)),
        action=jnp.broadcast_to(100.0 + ids + 0.01 * steps[:, :T], (ids.shape[0], T, 2)),
    )


def stored_ids(memory) -> list[int]:
    return [int(round(float(v))) for v in np.asarray(memory.data.obs[:, 0, 0])]


def test_init_shapes():
    m = mem.init_memory(7, T)
    chex.assert_shape(m.data.obs, (7, T + 1, 4))
    chex.assert_shape(m.data.target, (7, T + 1, 4))
    chex.assert_shape(m.data.action, (7, T, 2))
    assert m.capacity == 7 and int(m.size) == 0 and int(m.ptr) == 0
    assert m.size.dtype == jnp.int32 and m.ptr.dtype == jnp.int32


def test_add_three_batches_wraps_and_keeps_the_newest():
    m = mem.init_memory(4, T)
    m = mem.add(m, episodes([1, 2, 3]))
    assert (int(m.size), int(m.ptr)) == (3, 3)
    assert stored_ids(m) == [1, 2, 3, 0]  # slot 3 still empty
    m = mem.add(m, episodes([4, 5, 6]))
    assert (int(m.size), int(m.ptr)) == (4, 2)
    assert stored_ids(m) == [5, 6, 3, 4]
    m = jax.jit(mem.add)(m, episodes([7, 8, 9]))  # jittable too
    assert (int(m.size), int(m.ptr)) == (4, 1)
    assert sorted(stored_ids(m)) == [6, 7, 8, 9]  # the newest M = 4 episodes
    assert stored_ids(m) == [9, 6, 7, 8]
    # Whole episodes are moved: every field of a slot belongs to the same episode.
    ref = episodes([9, 6, 7, 8])
    for a, b in zip(jax.tree.leaves(m.data), jax.tree.leaves(ref)):
        np.testing.assert_array_equal(a, b)


def test_add_a_full_capacity_batch_and_too_many():
    m = mem.add(mem.init_memory(3, T), episodes([1]))
    m = mem.add(m, episodes([2, 3, 4]))
    assert sorted(stored_ids(m)) == [2, 3, 4] and int(m.size) == 3 and int(m.ptr) == 1
    with pytest.raises(ValueError, match="capacity 3"):
        mem.add(m, episodes([1, 2, 3, 4]))


def test_add_rejects_another_episode_length():
    m = mem.init_memory(3, T)
    bad = mem.Episodes(obs=jnp.zeros((1, T + 2, 4)), target=jnp.zeros((1, T + 2, 4)), action=jnp.zeros((1, T + 1, 2)))
    with pytest.raises(ValueError, match="episodes.obs"):
        mem.add(m, bad)


def test_add_rejects_a_wrong_field_shape_naming_it():
    m = mem.init_memory(3, T)
    bad = mem.Episodes(obs=jnp.zeros((1, T + 1, 4)), target=jnp.zeros((1, T + 1, 2)), action=jnp.zeros((1, T, 2)))
    with pytest.raises(ValueError, match="episodes.target"):
        mem.add(m, bad)


def test_sample_returns_only_stored_episodes_never_an_empty_slot():
    m = mem.add(mem.init_memory(10, T), episodes([1, 2, 3]))
    s = jax.jit(mem.sample, static_argnums=2)(jax.random.PRNGKey(0), m, 300)
    chex.assert_shape(s.obs, (300, T + 1, 4))
    chex.assert_shape(s.action, (300, T, 2))
    ids = np.rint(np.asarray(s.obs[:, 0, 0])).astype(int)
    assert set(ids.tolist()) == {1, 2, 3}  # all stored ones, never slot 3.. (zeros)
    ref = episodes([1, 2, 3])
    for i, k in enumerate(ids):
        for field in ("obs", "target", "action"):
            np.testing.assert_array_equal(getattr(s, field)[i], getattr(ref, field)[k - 1])
    # roughly uniform over the stored ones
    counts = np.bincount(ids, minlength=4)[1:]
    assert counts.min() > 60


def test_sample_after_wrap_around_draws_from_the_whole_ring():
    m = mem.init_memory(4, T)
    for batch in ([1, 2, 3], [4, 5, 6], [7, 8, 9]):
        m = mem.add(m, episodes(batch))
    s = mem.sample(jax.random.PRNGKey(1), m, 400)
    ids = set(np.rint(np.asarray(s.obs[:, 0, 0])).astype(int).tolist())
    assert ids == {6, 7, 8, 9}


def test_sample_depends_on_the_key():
    m = mem.add(mem.init_memory(10, T), episodes(list(range(1, 9))))
    a = mem.sample(jax.random.PRNGKey(0), m, 16).obs[:, 0, 0]
    b = mem.sample(jax.random.PRNGKey(1), m, 16).obs[:, 0, 0]
    c = mem.sample(jax.random.PRNGKey(0), m, 16).obs[:, 0, 0]
    np.testing.assert_array_equal(a, c)
    assert not np.array_equal(a, b)
