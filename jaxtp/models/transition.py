"""Transition model upsilon (paper, "Transition Model"): a GRU, a dense layer and two heads.

``(y_t [..., 4], u_t [..., 2])`` plus the GRU carry ``[..., H]`` give ``mu^dx [..., 4]`` and
``log sigma^dx [..., 4]`` (``sigma`` is a **variance**, as the paper's NLL writes it). The
predicted next state is ``x_hat = y + mu^dx`` (+ ``sqrt(sigma) * eps`` when sampled).

The log-variance passes through a soft bound (PETS-style, two softplus hinges) into
``[LOGVAR_MIN, LOGVAR_MAX]``, so the NLL cannot run away; inside the range it is ~identity.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxtp.models.gru import FusedGRUCell

LOGVAR_MIN = -16.0
LOGVAR_MAX = 2.0
OBS_DIM = 4
ACT_DIM = 2


def soft_bound(x, lo: float, hi: float):
    """Smoothly squash ``x`` into ``[lo, hi]``: ``lo + softplus(hi - softplus(hi - x) - lo)``."""
    x = hi - jax.nn.softplus(hi - x)
    return lo + jax.nn.softplus(x - lo)


class TransitionModel(nn.Module):
    hidden: int = 256
    dense: int = 256
    dtype: jnp.dtype = jnp.float32
    delta_scale: float = 1.0  # fixed scale of the mu^dx head (state changes per step are small)

    def setup(self):
        self.cell = FusedGRUCell(self.hidden, OBS_DIM + ACT_DIM, dtype=self.dtype)
        self.fc = nn.Dense(self.dense)
        self.mu = nn.Dense(OBS_DIM)
        self.logvar = nn.Dense(OBS_DIM)

    def advance(self, h, y, u):
        """GRU step on ``(y, u)``: new carry ``[..., H]`` (no heads)."""
        return self.cell(h, jnp.concatenate([y, u], -1))[0]

    def head(self, h):
        """``h [..., H] -> (mu^dx [..., 4], log sigma^dx [..., 4])``."""
        z = nn.leaky_relu(self.fc(h))
        return self.delta_scale * self.mu(z), soft_bound(self.logvar(z), LOGVAR_MIN, LOGVAR_MAX)

    def __call__(self, h, y, u):
        """One step: ``(carry, y, u) -> (carry', (mu^dx, log sigma^dx))``."""
        h = self.advance(h, y, u)
        return h, self.head(h)

    def initialize_carry(self, batch_shape: tuple[int, ...] = ()):
        return jnp.zeros(batch_shape + (self.hidden,), jnp.float32)


def sample_next(key, y, mu_delta, logvar, sample: bool):
    """``x_hat = y + mu^dx (+ exp(logvar / 2) * eps)`` via the reparametrization trick."""
    mean = y + mu_delta
    if not sample:
        return mean
    return mean + jnp.exp(0.5 * logvar) * jax.random.normal(key, mean.shape, mean.dtype)
