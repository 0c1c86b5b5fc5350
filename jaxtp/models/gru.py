"""A GRU cell laid out for XLA's CPU fast path, numerically identical to ``flax.linen.GRUCell``.

Equations (as Flax's cell)::

    r = sigmoid(x Wi_r + bi_r + h Wh_r)
    z = sigmoid(x Wi_z + bi_z + h Wh_z)
    n = tanh(x Wi_n + bi_n + r * (h Wh_n + bh_n))
    h' = (1 - z) * n + z * h

Each gate has its own ``[in, H]`` and ``[H, H]`` kernel in the plain ``x @ W`` layout, so every
dot's output is a whole, contiguous gate and XLA fuses the gate arithmetic into it. Measured
here (batch 1024, 200 steps, H = 256, forward + backward): one fused ``[H, 3H]`` dot whose
output is sliced per gate takes 8.8 s, a ``[3, H, H]`` batched einsum 14.4 s, and per-gate dots
3.6 s — slicing the fused output breaks fusion and costs more than the dot.

With ``dtype=bfloat16`` only the hidden-state dots take bf16 inputs (float32 accumulation); the
input dots stay float32, because the inputs are states whose per-step changes are far below
bf16's resolution (8 bits: a position of 0.5 is rounded by up to 0.002).

Teacher-forced passes over whole sequences use ``jaxtp.models.gru_scan``, the same arithmetic
with a hand-written backward pass.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

Array = jax.Array
GATES = ("r", "z", "n")


class FusedGRUCell(nn.Module):
    """GRU with ``features`` hidden units. Carry ``[..., H]``; input ``[..., in_features]``."""

    features: int
    in_features: int
    dtype: jnp.dtype = jnp.float32  # hidden-state matmul input dtype (bfloat16: float32 accumulation)

    def setup(self):
        H, n_in = self.features, self.in_features
        self.wi = {g: self.param(f"input_kernel_{g}", nn.initializers.lecun_normal(), (n_in, H)) for g in GATES}
        self.bi = {g: self.param(f"input_bias_{g}", nn.initializers.zeros_init(), (H,)) for g in GATES}
        self.wh = {g: self.param(f"hidden_kernel_{g}", nn.initializers.orthogonal(), (H, H)) for g in GATES}
        self.bh_n = self.param("hidden_bias_n", nn.initializers.zeros_init(), (H,))

    def __call__(self, h: Array, x: Array) -> tuple[Array, Array]:
        """Flax-cell convention: ``(carry, x) -> (new_carry, output)`` with output = new carry."""
        hh = tuple(hidden_dot(h, self.wh[g], self.dtype) for g in GATES)
        h, _ = gru_gates(h, x, [self.wi[g] for g in GATES], [self.bi[g] for g in GATES], hh, self.bh_n)
        return h, h

    def initialize_carry(self, batch_shape: tuple[int, ...] = ()) -> Array:
        return jnp.zeros(batch_shape + (self.features,), jnp.float32)


def hidden_dot(x: Array, w: Array, dtype) -> Array:
    """``x @ w``; with a low-precision ``dtype`` its inputs are cast and it accumulates in float32."""
    if dtype == jnp.float32:
        return x @ w
    return jnp.matmul(x.astype(dtype), w.astype(dtype), preferred_element_type=jnp.float32)


def gru_gates(h: Array, x: Array, wi, bi, hh, bh_n: Array):
    """The GRU equations given the hidden products ``hh = (h Wh_r, h Wh_z, h Wh_n)``; ``wi``,
    ``bi`` are per-gate (r, z, n) input kernels and biases. Returns ``(h', (r, z, n, hh_n))``
    with ``hh_n = h Wh_n + bh_n`` (the gates are what a backward pass needs). Input dots stay
    float32: ``x`` holds states whose per-step changes are below bf16's resolution."""
    r = jax.nn.sigmoid(x @ wi[0] + bi[0] + hh[0])
    z = jax.nn.sigmoid(x @ wi[1] + bi[1] + hh[1])
    hh_n = hh[2] + bh_n
    n = jnp.tanh(x @ wi[2] + bi[2] + r * hh_n)
    return (1.0 - z) * n + z * h, (r, z, n, hh_n)


def from_flax_gru_params(p: dict) -> dict:
    """Convert ``flax.linen.GRUCell`` params (ir, iz, in with bias; hr, hz without; hn with)."""
    out = {"hidden_bias_n": p["hn"]["bias"]}
    for g in GATES:
        out[f"input_kernel_{g}"] = p[f"i{g}"]["kernel"]
        out[f"input_bias_{g}"] = p[f"i{g}"]["bias"]
        out[f"hidden_kernel_{g}"] = p[f"h{g}"]["kernel"]
    return out
