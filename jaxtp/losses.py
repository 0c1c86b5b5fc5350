"""The paper's two losses."""

from __future__ import annotations

import jax.numpy as jnp

POSITION_GAIN = (1.0, 1.0, 0.0, 0.0)  # the target gain x_g of the appendix


def target_gain(velocity_gain: float = 0.0) -> tuple[float, float, float, float]:
    """``x_g [4]``: 1 for the position, ``velocity_gain`` for the velocity (the appendix: 0)."""
    return (1.0, 1.0, velocity_gain, velocity_gain)


def gaussian_nll(mean, logvar, target, eps: float = 1e-6):
    """``1/2 mean(log max(s, eps) + (mean - target)^2 / max(s, eps))`` with ``s = exp(logvar)``
    a variance; averaged over every axis (steps, episodes, dimensions). Constant omitted."""
    var = jnp.maximum(jnp.exp(logvar), eps)
    return 0.5 * jnp.mean(jnp.log(var) + (mean - target) ** 2 / var)


def policy_loss(x_hat, target, gain=POSITION_GAIN):
    """``mean over leading axes of sum_d g_d (x_hat_d - x_target_d)^2``; ``[..., 4]`` inputs."""
    return jnp.mean(jnp.sum(jnp.asarray(gain) * (x_hat - target) ** 2, -1))
