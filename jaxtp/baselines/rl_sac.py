"""rejax's SAC with a uniform replay sampler: the same algorithm, ~3x cheaper per gradient step here.

rejax 0.1.3's ``ReplayBuffer.sample`` draws a minibatch *without* replacement through
``jax.random.choice(..., replace=False, p=...)``, which sorts Gumbel keys over the whole buffer
(``buffer_size`` entries) at every gradient step. Here the minibatch is drawn uniformly *with*
replacement from the filled entries (``jax.random.randint``), as Stable-Baselines3 and CleanRL do;
512 draws from >= 10 k entries repeat an entry in about 1.3 pairs per batch (512^2 / (2 * 10^4)),
and far fewer once the buffer fills. Measured by ``make bench-rl`` (6 vmapped agents, 300 k buffer):
15.7 -> 5.2 ms per gradient step at batch 256, 22.2 -> 9.9 ms at batch 512. Everything else
(networks, losses, entropy tuning, target updates) is rejax's ``SAC`` unchanged.
"""

from __future__ import annotations

from functools import partial

import jax
import rejax
from rejax.algos.algorithm import register_init
from rejax.buffers import Minibatch, ReplayBuffer


class UniformReplayBuffer(ReplayBuffer):
    """rejax's ``ReplayBuffer`` whose ``sample`` draws uniformly with replacement."""

    @partial(jax.jit, static_argnames=("num",))
    def sample(self, num: int, rng: jax.Array) -> Minibatch:
        """``num`` transitions, indices uniform over the ``num_entries`` filled ones (with replacement)."""
        index = jax.random.randint(rng, (num,), 0, self.num_entries)
        return jax.tree.map(lambda arr: arr[index], self.data)


class SAC(rejax.SAC):
    """``rejax.SAC`` whose replay buffer is a ``UniformReplayBuffer``."""

    @register_init
    def initialize_replay_buffer(self, rng):
        return {"replay_buffer": UniformReplayBuffer.empty(self.buffer_size, self.obs_space, self.action_space)}
