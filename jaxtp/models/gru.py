"""A GRU cell with fused gate weights, numerically identical to ``flax.linen.GRUCell``.

``flax.linen.GRUCell`` runs six small dots per step (one per gate and input). Here the input
and hidden projections are one ``[in, 3H]`` and one ``[H, 3H]`` dot in the plain ``x @ W``
layout, so XLA emits two large dots per step and fuses the gate arithmetic. Equations (as
Flax's cell)::

    r = sigmoid(x Wi_r + bi_r + h Wh_r)
    z = sigmoid(x Wi_z + bi_z + h Wh_z)
    n = tanh(x Wi_n + bi_n + r * (h Wh_n + bh_n))
    h' = (1 - z) * n + z * h

The input projection does not depend on ``h``: ``project_inputs`` computes it for a whole
sequence in one dot before the scan (teacher forcing), and ``step_projected`` does the rest.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

Array = jax.Array


class FusedGRUCell(nn.Module):
    """GRU with ``features`` hidden units. Carry ``[..., H]``; input ``[..., in_features]``."""

    features: int
    in_features: int
    dtype: jnp.dtype = jnp.float32  # matmul input dtype (bfloat16 = f32 accumulation)

    def setup(self):
        H = self.features
        self.hidden_kernel = self.param("hidden_kernel", nn.initializers.orthogonal(), (H, 3 * H))
        self.hidden_bias = self.param("hidden_bias", nn.initializers.zeros_init(), (H,))
        self.input_kernel = self.param("input_kernel", nn.initializers.lecun_normal(), (self.in_features, 3 * H))
        self.input_bias = self.param("input_bias", nn.initializers.zeros_init(), (3 * H,))

    def project_inputs(self, x: Array) -> Array:
        """``x [..., in] -> [..., 3H]``: the hidden-independent part of the gates."""
        return _dot(x, self.input_kernel, self.dtype) + self.input_bias

    def step_projected(self, h: Array, xp: Array) -> Array:
        """One step from projected inputs ``xp [..., 3H]``; returns the new carry ``[..., H]``."""
        H = self.features
        hp = _dot(h, self.hidden_kernel, self.dtype)
        r = jax.nn.sigmoid(xp[..., :H] + hp[..., :H])
        z = jax.nn.sigmoid(xp[..., H : 2 * H] + hp[..., H : 2 * H])
        n = jnp.tanh(xp[..., 2 * H :] + r * (hp[..., 2 * H :] + self.hidden_bias))
        return (1.0 - z) * n + z * h

    def __call__(self, h: Array, x: Array) -> tuple[Array, Array]:
        """Flax-cell convention: ``(carry, x) -> (new_carry, output)`` with output = new carry."""
        h = self.step_projected(h, self.project_inputs(x))
        return h, h

    def initialize_carry(self, batch_shape: tuple[int, ...] = ()) -> Array:
        return jnp.zeros(batch_shape + (self.features,), jnp.float32)


def _dot(x: Array, w: Array, dtype) -> Array:
    """``x @ w`` with inputs cast to ``dtype`` and float32 accumulation/result."""
    return jnp.matmul(x.astype(dtype), w.astype(dtype), preferred_element_type=jnp.float32)


def from_flax_gru_params(p: dict) -> dict:
    """Convert ``flax.linen.GRUCell`` params (ir, iz, in with bias; hr, hz without; hn with)
    to ``FusedGRUCell``'s."""
    cat = lambda *xs: jnp.concatenate(xs, -1)  # noqa: E731
    return {
        "input_kernel": cat(p["ir"]["kernel"], p["iz"]["kernel"], p["in"]["kernel"]),
        "input_bias": cat(p["ir"]["bias"], p["iz"]["bias"], p["in"]["bias"]),
        "hidden_kernel": cat(p["hr"]["kernel"], p["hz"]["kernel"], p["hn"]["kernel"]),
        "hidden_bias": p["hn"]["bias"],
    }
