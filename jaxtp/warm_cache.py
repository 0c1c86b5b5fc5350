"""Algorithm 3's warm-ups computed once per iteration for every stored episode (an exact saving).

A rollout's warm-up (upsilon teacher-forced on ``w`` recorded steps from a zero carry) depends
only on its episode, its offset and upsilon's parameters, and Algorithm 3 does not change
upsilon. With the paper's fixed offsets ``k * w`` there are at most ``M * R`` distinct
warm-ups (``M`` memory slots, ``R = len(cfg.rollout_starts)``), against ``n_pi * N_pi * R``
rollouts per iteration (paper: 9 000 against 184 320). ``compute`` runs them once, after
Algorithm 2; each batch gathers its rows (``gather``) and ``imagined_loss(..., warm=...)``
skips its own warm-up. Unfilled slots are computed too (static shapes) but never drawn.

float32: the loss is bit for bit the one without the cache (tested at the tests' shapes, and
checked at H = 256 with 1 200 cached against 384 inline rows). bfloat16: bit for bit at the
tests' shapes; at H = 256 the last bits differ (relative 1e-7), because XLA:CPU's bf16 dot
accumulates in an order that depends on the batch width.

With random offsets (``policy_rollouts > 0``) every offset in ``[0, T - w - r]`` can occur:
``M * (T - w - r + 1)`` warm-ups (paper: 226 500) would cost more than the rollouts drawn, and
a warm-up restarts from a zero carry, so offsets share no prefix. No cache there.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxtp import algorithms as alg
from jaxtp.config import TrainConfig
from jaxtp.memory import Memory


def applies(cfg: TrainConfig) -> bool:
    """Whether warm-ups are cached: with the paper's fixed rollout offsets."""
    return cfg.policy_rollouts == 0


def compute(cfg: TrainConfig, transition_params, memory: Memory):
    """Every slot's warm-ups at the fixed offsets: ``(h [M, R, H], mu [M, R, 4], logvar [M, R, 4])``."""
    M, R = memory.capacity, len(cfg.rollout_starts)
    starts = jnp.broadcast_to(jnp.asarray(cfg.rollout_starts, jnp.int32), (M, R))
    win = alg.windows(memory.data, starts, cfg.warmup_steps)  # [M*R, w+1, ...]
    return jax.tree.map(lambda a: a.reshape((M, R) + a.shape[1:]), alg.rollout_warm_up(transition_params, cfg, win))


def gather(cache, idx):
    """The rows for episodes ``idx [B]`` in ``windows``' order: ``(h [B*R, H], mu, logvar)``."""
    return jax.tree.map(lambda a: a[idx].reshape((-1,) + a.shape[2:]), cache)
