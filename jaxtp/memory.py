"""Episode memory: a fixed-capacity ring buffer of whole episodes, a pytree of arrays.

Fields for capacity ``M`` and episode length ``T``: ``obs [M, T+1, 4]`` (so ``y = obs[:, :-1]``
and ``y' = obs[:, 1:]``), ``target [M, T+1, 4]``, ``action [M, T, 2]``; ``size`` and ``ptr``
are int32 scalars. ``add`` overwrites the oldest episodes once full.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct


class Episodes(struct.PyTreeNode):
    obs: jax.Array  # [N, T+1, 4]
    target: jax.Array  # [N, T+1, 4]
    action: jax.Array  # [N, T, 2]


class Memory(struct.PyTreeNode):
    data: Episodes  # leading axis M
    size: jax.Array  # [] int32, number of stored episodes
    ptr: jax.Array  # [] int32, next slot to write

    @property
    def capacity(self) -> int:
        return self.data.obs.shape[0]


def init_memory(capacity: int, episode_steps: int) -> Memory:
    T = episode_steps

    def zeros(*s):
        return jnp.zeros(s, jnp.float32)

    data = Episodes(obs=zeros(capacity, T + 1, 4), target=zeros(capacity, T + 1, 4), action=zeros(capacity, T, 2))
    return Memory(data=data, size=jnp.zeros((), jnp.int32), ptr=jnp.zeros((), jnp.int32))


def add(memory: Memory, episodes: Episodes) -> Memory:
    """Write a batch ``[E, ...]`` of episodes (``E <= capacity``) at the ring pointer."""
    E, M = episodes.obs.shape[0], memory.capacity
    for name in ("obs", "target", "action"):
        new, buf = getattr(episodes, name), getattr(memory.data, name)
        if new.shape[1:] != buf.shape[1:]:
            raise ValueError(
                f"episodes.{name} must have shape [E, {', '.join(map(str, buf.shape[1:]))}], got {new.shape}"
            )
    if E > M:
        raise ValueError(f"cannot add {E} episodes to a memory of capacity {M}")
    idx = (memory.ptr + jnp.arange(E)) % M
    data = jax.tree.map(lambda buf, new: buf.at[idx].set(new), memory.data, episodes)
    return Memory(data=data, size=jnp.minimum(memory.size + E, M), ptr=(memory.ptr + E) % M)


def sample_indices(key: chex.PRNGKey, memory: Memory, n: int) -> chex.Array:
    """The slots ``[n]`` that ``sample`` draws: uniform over the stored episodes, with replacement."""
    return jax.random.randint(key, (n,), 0, jnp.maximum(memory.size, 1))


def sample(key: chex.PRNGKey, memory: Memory, n: int) -> Episodes:
    """``n`` stored episodes drawn uniformly with replacement; ``[n, ...]``."""
    idx = sample_indices(key, memory, n)
    return jax.tree.map(lambda buf: buf[idx], memory.data)
