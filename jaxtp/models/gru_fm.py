"""Feature-major building blocks: the GRU cell, the transition heads and dense layers with
activations laid out ``[features, batch]`` (batch as the minor dimension), forward and
hand-written backward.

Why feature-major: XLA:CPU runs bf16 dots with f32 accumulation at ~1 TFLOP/s when they are
``[M, K] @ [K, N]`` or contract the last dimension of both operands, but at ~0.2 TFLOP/s
(below fp32) when they contract the first dimension of both — the layout of every weight
gradient ``X[B, in]^T @ dY[B, out]`` in the usual batch-major layout. With ``[H, B]``
activations the forward ``W^T [G, H] @ h [H, B]`` and the input gradient ``W [H, G] @ dG [G, B]``
are plain dots and the weight gradient ``h [H, B] . dG [G, B]`` contracts the minor (batch)
dimension of both: every dot is in a fast layout. An explicit transpose feeding a dot is folded
into it by XLA, so the transposed weights are made outside the scans that use them.

The equations are ``jaxtp.models.gru.gru_gates`` (Flax's GRU cell) and ``TransitionModel.head``
(dense, leaky ReLU, the two heads concatenated as one ``[D, 8]`` kernel). With a low-precision
``dtype`` only the large dots (hidden-state dots, the head's ``[H, D]`` layer and their
gradients) take bf16 inputs, accumulating in float32; the GRU's input dots and the 8-wide
output head stay float32 (see ``jaxtp.models.gru``).
"""

from __future__ import annotations

import functools
from typing import NamedTuple, cast

import jax
import jax.numpy as jnp

from jaxtp.models.gru import GATES

Array = jax.Array
LEAKY_SLOPE = 0.01  # flax.linen.leaky_relu's default


def dot(a: Array, b: Array, dtype=jnp.float32) -> Array:
    """``a [M, K] @ b [K, N]``; a low-precision ``dtype`` casts the inputs and accumulates in f32."""
    if dtype == jnp.float32:
        return a @ b
    return jnp.matmul(a.astype(dtype), b.astype(dtype), preferred_element_type=jnp.float32)


def dot_nt(a: Array, b: Array, dtype=jnp.float32) -> Array:
    """``a [M, N] . b [K, N] -> [M, K]``: contracts the minor (batch) dimension of both."""
    dn = (((1,), (1,)), ((), ()))
    if dtype == jnp.float32:
        return jax.lax.dot_general(a, b, dn)
    return jax.lax.dot_general(a.astype(dtype), b.astype(dtype), dn, preferred_element_type=jnp.float32)


@functools.partial(jax.custom_vjp, nondiff_argnums=(3,))
def _linear(w_t: Array, w: Array, x: Array, dtype=jnp.float32) -> Array:
    """``w_t [out, in] @ x [in, B]`` for autodiff in fast layouts: ``w`` is the same weight as
    ``[in, out]`` (made outside the scan that uses it: a transpose inside is folded into the
    dot), so the input gradient is ``w @ dy`` and the weight gradient ``dy . x`` contracts the
    batch of both. The gradient reaches the weight through ``w_t`` only (``w`` gets none); give
    float32 weights where that gradient is wanted (``dtype`` casts them inside the dot)."""
    return dot(w_t, x, dtype)


def _linear_fwd(w_t, w, x, dtype):
    return dot(w_t, x, dtype), (w, x)


def _linear_bwd(dtype, res, dy):
    w, x = res  # a weight stored in bf16 gets a bf16 cotangent (f32 weights: f32, as in the policy)
    return dot_nt(dy, x, dtype).astype(w.dtype), None, dot(w, dy, dtype)


_linear.defvjp(_linear_fwd, _linear_bwd)


def linear(w_t: Array, w: Array, x: Array, dtype=jnp.float32) -> Array:
    """``w_t @ x`` with the layout-aware VJP of ``_linear`` (a typed entry point)."""
    return cast(Array, _linear(w_t, w, x, dtype))


def pack(x: Array, dtype) -> Array:
    """``x`` rounded to ``dtype`` for storage between passes. bf16 is stored as its uint16 bits:
    XLA:CPU turns a bf16 ``dynamic-update-slice`` (a scan output) into converting the whole
    stacked buffer to f32 and back at every step; a uint16 one is updated in place."""
    if dtype == jnp.float32:
        return x
    return jax.lax.bitcast_convert_type(x.astype(dtype), jnp.uint16) if dtype == jnp.bfloat16 else x.astype(dtype)


def unpack(x: Array) -> Array:
    """``pack``'s inverse, as float32."""
    if x.dtype == jnp.uint16:
        x = jax.lax.bitcast_convert_type(x, jnp.bfloat16)
    return x.astype(jnp.float32)


def leaky(a: Array) -> Array:
    return jnp.where(a >= 0, a, LEAKY_SLOPE * a)


def leaky_grad(a: Array, d: Array) -> Array:
    """``d * leaky'(a)``."""
    return jnp.where(a >= 0, d, LEAKY_SLOPE * d)


class GRUWeights(NamedTuple):
    """One ``FusedGRUCell``'s weights, gates stacked (r, z, n) and made once per pass."""

    wi_t: Array  # [3H, in] float32: forward input dot
    wi: Array  # [in, 3H] float32: input gradient
    bi: Array  # [3H, 1]
    wh_t: Array  # [3H, H] dtype: forward hidden dot
    wh: Array  # [H, 3H] dtype: hidden-state gradient
    bh_n: Array  # [H, 1]


def gru_weights(cell: dict, dtype) -> GRUWeights:
    """``GRUWeights`` from ``FusedGRUCell`` params (per-gate ``[in, H]``, ``[H, H]``, ``[H]``)."""
    wi = jnp.concatenate([cell[f"input_kernel_{g}"] for g in GATES], -1)
    wh = jnp.concatenate([cell[f"hidden_kernel_{g}"] for g in GATES], -1)
    bi = jnp.concatenate([cell[f"input_bias_{g}"] for g in GATES])[:, None]
    return GRUWeights(wi.T, wi, bi, wh.T.astype(dtype), wh.astype(dtype), cell["hidden_bias_n"][:, None])


def gru_grads_to_params(d_wi: Array, d_bi: Array, d_wh: Array, d_bh_n: Array) -> dict:
    """Stacked gradients ``[in, 3H]``, ``[3H]``, ``[H, 3H]``, ``[H]`` -> ``FusedGRUCell`` param tree."""
    H = d_bh_n.shape[0]
    out = {"hidden_bias_n": d_bh_n}
    for i, g in enumerate(GATES):
        s = slice(i * H, (i + 1) * H)
        out[f"input_kernel_{g}"], out[f"input_bias_{g}"], out[f"hidden_kernel_{g}"] = d_wi[:, s], d_bi[s], d_wh[:, s]
    return out


def gru_step(w: GRUWeights, h: Array, x: Array, dtype) -> tuple[Array, Array]:
    """``h [H, B]``, ``x [in, B]`` -> ``(h' [H, B], gates [4H, B])`` with gates ``(r, z, n, hh_n)``
    stacked, ``hh_n = Wh_n^T h + bh_n``. Autodiff of it runs in fast layouts (``linear``)."""
    H = h.shape[0]
    gh = linear(w.wh_t, w.wh, h, dtype)  # [3H, B]: the three hidden dots as one
    gi = linear(w.wi_t, w.wi, x) + w.bi  # [3H, B], float32
    r = jax.nn.sigmoid(gi[:H] + gh[:H])
    z = jax.nn.sigmoid(gi[H : 2 * H] + gh[H : 2 * H])
    hh_n = gh[2 * H :] + w.bh_n
    n = jnp.tanh(gi[2 * H :] + r * hh_n)
    return (1.0 - z) * n + z * h, jnp.concatenate([r, z, n, hh_n])


def gru_step_bwd(w: GRUWeights, dh: Array, h_prev: Array, gates: Array, dtype):
    """Backward of ``gru_step`` (``h_prev``, ``gates`` as ``pack`` stored them) given
    ``dL/dh' [H, B]``: ``(dh_prev [H, B], d_gh [3H, B],
    d_gi [3H, B])`` where ``d_gh``/``d_gi`` are the gradients of the hidden/input pre-activations
    (they differ in the n block: ``r * da_n`` against ``da_n``)."""
    H = dh.shape[0]
    r, z, n, hh_n = (unpack(gates[i * H : (i + 1) * H]) for i in range(4))
    h_prev = unpack(h_prev)
    da_n = dh * (1.0 - z) * (1.0 - n * n)
    da_r = da_n * hh_n * r * (1.0 - r)
    da_z = dh * (h_prev - n) * z * (1.0 - z)
    d_gh = jnp.concatenate([da_r, da_z, da_n * r])
    d_gi = jnp.concatenate([da_r, da_z, da_n])
    dh_prev = dh * z + dot(w.wh, d_gh, dtype)
    return dh_prev, d_gh, d_gi


class HeadWeights(NamedTuple):
    """``TransitionModel.head``: ``o = W2^T leaky(W1^T h + b1) + b2``, ``o [8]`` = (mu, logvar)
    before their scale and bound."""

    w1_t: Array  # [D, H] dtype
    w1: Array  # [H, D] dtype
    b1: Array  # [D, 1]
    w2_t: Array  # [8, D] float32
    w2: Array  # [D, 8] float32
    b2: Array  # [8, 1]


def head_weights(params: dict, dtype) -> HeadWeights:
    """From ``TransitionModel`` params (``fc``, ``mu``, ``logvar`` Dense layers)."""
    w1 = params["fc"]["kernel"]
    w2 = jnp.concatenate([params["mu"]["kernel"], params["logvar"]["kernel"]], -1)
    b2 = jnp.concatenate([params["mu"]["bias"], params["logvar"]["bias"]])[:, None]
    return HeadWeights(w1.T.astype(dtype), w1.astype(dtype), params["fc"]["bias"][:, None], w2.T, w2, b2)


def head_grads_to_params(d_w1: Array, d_b1: Array, d_w2: Array, d_b2: Array) -> dict:
    k = d_w2.shape[1] // 2
    return {
        "fc": {"kernel": d_w1, "bias": d_b1},
        "mu": {"kernel": d_w2[:, :k], "bias": d_b2[:k]},
        "logvar": {"kernel": d_w2[:, k:], "bias": d_b2[k:]},
    }


def head(w: HeadWeights, h: Array, dtype) -> tuple[Array, Array]:
    """``h [H, B] -> (o [8, B], a1 [D, B])`` (``a1``: the hidden layer before its activation)."""
    a1 = linear(w.w1_t, w.w1, h, dtype) + w.b1
    return linear(w.w2_t, w.w2, leaky(a1)) + w.b2, a1


def head_bwd(w: HeadWeights, d_o: Array, a1: Array, dtype) -> tuple[Array, Array]:
    """Backward of ``head`` (``a1`` as ``pack`` stored it) given ``dL/do [8, B]``: ``(dh [H, B], da1 [D, B])``."""
    da1 = leaky_grad(unpack(a1), w.w2 @ d_o)
    return dot(w.w1, da1, dtype), da1
