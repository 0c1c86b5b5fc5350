"""The paper's LQR baseline (appendix "LQR Baseline"): continuous-time A, B, Q, R through
``control.lqr``, acting on the observation, ``u = clip(-K (y - x_target), -u_max, u_max)``."""

from __future__ import annotations

import dataclasses
from typing import Any

import control
import jax
import jax.numpy as jnp
import numpy as np

from jaxtp.validation import ConfigError, check_shape, is_finite_number

# The gain printed in the paper's appendix, for kappa = 5.
PAPER_K = np.array([[3.16227766, 0.0, 1.50496215, 0.0], [0.0, 3.16227766, 0.0, 1.50496215]], dtype=np.float64)


def lqr_matrices(kappa: float = 5.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A [4,4], B [4,2], Q [4,4], R [2,2])`` exactly as the appendix writes them."""
    if not is_finite_number(kappa) or kappa <= 0:
        raise ConfigError(f"kappa must be a positive finite number, got {kappa!r}")
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    B = np.zeros((4, 2))
    B[2, 0] = B[3, 1] = kappa
    Q = np.diag([1.0, 1.0, 0.1, 0.1])
    R = np.diag([0.1, 0.1])
    return A, B, Q, R


def lqr_gain(kappa: float = 5.0) -> np.ndarray:
    """The continuous-time LQR gain ``K [2, 4]`` from ``control.lqr`` (float64)."""
    K, _, _ = control.lqr(*lqr_matrices(kappa))
    return np.asarray(K, dtype=np.float64)


def lqr_action(K: jax.Array, obs: jax.Array, target: jax.Array, u_max: float = 1.0) -> jax.Array:
    """``clip(-K (y - x_target), -u_max, u_max)``; ``obs, target [..., 4]`` -> ``[..., 2]``."""
    check_shape("obs", obs, (4,))
    check_shape("target", target, (4,))
    err = jnp.asarray(obs) - jnp.asarray(target)
    return jnp.clip(-err @ jnp.asarray(K, jnp.float32).T, -u_max, u_max)


@dataclasses.dataclass(frozen=True)
class LQRController:
    """LQR as a ``jaxtp.controller.Controller``; its params are ``K [2, 4]``."""

    u_max: float = 1.0

    def init_carry(self, params: Any) -> Any:
        return ()

    def act(self, params: Any, carry: Any, obs: jax.Array, target: jax.Array, key: jax.Array) -> tuple[jax.Array, Any]:
        return lqr_action(params, obs, target, self.u_max), carry

    @staticmethod
    def params(kappa: float = 5.0) -> jax.Array:
        return jnp.asarray(lqr_gain(kappa), jnp.float32)
