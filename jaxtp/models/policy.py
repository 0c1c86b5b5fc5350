"""Policy pi (paper, "Policy Model"): ``(x [..., 4], x_target [..., 4]) -> u ~ N(mu^u, sigma^u)``.

``mu^u = tanh(.)`` and ``log sigma^u`` (here ``sigma^u`` is the **standard deviation**, bounded
to ``[LOG_STD_MIN, LOG_STD_MAX]``). Two architectures share one step interface with an explicit
carry: the default MLP (carry ``()``) and a GRU policy (the Table's other reading).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxtp.models.gru import FusedGRUCell

LOG_STD_MIN = -10.0
LOG_STD_MAX = 1.0
ACT_DIM = 2


class _Heads(nn.Module):
    def setup(self):
        self.mu = nn.Dense(ACT_DIM)
        self.log_std = nn.Dense(ACT_DIM, bias_init=nn.initializers.zeros_init())

    def __call__(self, z):
        return jnp.tanh(self.mu(z)), jnp.clip(self.log_std(z), LOG_STD_MIN, LOG_STD_MAX)


class PolicyMLP(nn.Module):
    """Two hidden layers of ``hidden`` units with leaky ReLU. Carry: ``()``."""

    hidden: int = 256

    @nn.compact
    def __call__(self, carry, x, target):
        z = jnp.concatenate([x, target], -1)
        z = nn.leaky_relu(nn.Dense(self.hidden)(z))
        z = nn.leaky_relu(nn.Dense(self.hidden)(z))
        return carry, _Heads()(z)

    def initialize_carry(self, batch_shape: tuple[int, ...] = ()):
        return ()


class PolicyGRU(nn.Module):
    """A GRU of ``hidden`` units, then one dense layer with leaky ReLU. Carry ``[..., H]``."""

    hidden: int = 256

    @nn.compact
    def __call__(self, carry, x, target):
        h, _ = FusedGRUCell(self.hidden, 8)(carry, jnp.concatenate([x, target], -1))
        z = nn.leaky_relu(nn.Dense(self.hidden)(h))
        return h, _Heads()(z)

    def initialize_carry(self, batch_shape: tuple[int, ...] = ()):
        return jnp.zeros(batch_shape + (self.hidden,), jnp.float32)


def make_policy(arch: str, hidden: int) -> nn.Module:
    if arch == "mlp":
        return PolicyMLP(hidden)
    if arch == "gru":
        return PolicyGRU(hidden)
    raise ValueError(f"policy arch must be 'mlp' or 'gru', got {arch!r}")


def sample_action(key, mu, log_std, u_max: float, deterministic: bool) -> jax.Array:
    """``clip(mu + exp(log_std) * eps, -u_max, u_max)`` (reparametrized), or ``mu``."""
    if deterministic:
        return mu
    u = mu + jnp.exp(log_std) * jax.random.normal(key, mu.shape, mu.dtype)
    return jnp.clip(u, -u_max, u_max)


@dataclasses.dataclass(frozen=True)
class PolicyController:
    """A learned policy as a ``jaxtp.controller.Controller``; params are the Flax params."""

    arch: str = "mlp"
    hidden: int = 256
    deterministic: bool = True
    u_max: float = 1.0

    @property
    def module(self) -> nn.Module:
        return make_policy(self.arch, self.hidden)

    def init_carry(self, params: Any) -> Any:
        return self.module.initialize_carry(())

    def act(self, params: Any, carry: Any, obs: jax.Array, target: jax.Array, key: jax.Array) -> tuple[jax.Array, Any]:
        carry, (mu, log_std) = self.module.apply({"params": params}, carry, obs, target)
        return sample_action(key, mu, log_std, self.u_max, self.deterministic), carry
