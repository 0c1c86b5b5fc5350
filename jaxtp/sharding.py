"""Data parallelism over every device JAX sees (GPUs of a machine, or hosts via
``jax.distributed.initialize()`` before first use).

Inside the jitted iteration, each sampled batch of episodes is constrained to be split along
its episode axis over a 1-D ``Mesh`` named ``"data"``; XLA's SPMD partitioner then runs each
device's share and all-reduces the gradients. Seeds of a multi-seed run are placed the same
way along their leading axis. With one device every function here is the identity.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "data"


@functools.lru_cache(maxsize=None)
def data_mesh() -> Mesh:
    return Mesh(np.asarray(jax.devices()), (AXIS,))


def _leading_sharding(x):
    """Sharding along ``x``'s first axis, or None when it does not divide over the devices."""
    n = jax.device_count()
    if n == 1 or x.ndim == 0 or x.shape[0] % n:
        return None
    return NamedSharding(data_mesh(), PartitionSpec(AXIS, *([None] * (x.ndim - 1))))


def constrain_batch(tree, enabled: bool = True):
    """Inside ``jit``: split every leaf along its leading (episode) axis over the devices."""
    if not enabled or jax.device_count() == 1:
        return tree

    def one(x):
        s = _leading_sharding(x)
        return x if s is None else jax.lax.with_sharding_constraint(x, s)

    return jax.tree.map(one, tree)


def place_seeds(tree):
    """Outside ``jit``: put a multi-seed state's leaves on the devices along the seed axis."""
    if jax.device_count() == 1:
        return tree

    def one(x):
        s = _leading_sharding(x)
        return x if s is None else jax.device_put(x, s)

    return jax.tree.map(one, tree)
