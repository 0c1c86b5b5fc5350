"""A teacher-forced GRU pass over a whole sequence with a hand-written backward pass.

``gru_scan(params, h0 [B, H], x [T, B, in]) -> hs [T, B, H]`` computes exactly what scanning
``FusedGRUCell`` does (same parameters, same equations), but its VJP is one reverse
``lax.scan`` written out by hand instead of JAX's transpose of the forward scan. Why:

* JAX's transposed scan stacks each step's input cotangents into ``[T, B, 3H]`` buffers and
  adds one small op per gate and bias; on a CPU each op inside a 200-step loop costs dispatch
  time. Here the three gate gradients are concatenated into one ``[B, 3H]`` array, so the
  hidden-state gradient and the hidden-kernel gradient are one dot each (not three), every
  weight and bias gradient is accumulated in the loop carry (the input kernel and its bias
  share one dot through a column of ones), and nothing but ``dx`` leaves the loop (XLA drops
  it when no one asks for it, as in Algorithm 2 where the inputs are recorded data).
* The hidden-state gradient uses pre-transposed weights, so its dot is in the plain
  ``A @ W`` layout, the one for which XLA's CPU bf16 dots are fast.

* The forward takes the three hidden dots as one ``[H, 3H]`` dot. (For the autodiffed cell that
  layout is slower, because the transpose of its slices pads and adds; here the backward is
  ours.)

Measured here (batch 1024, 50 steps, H = 256, forward + backward, min of 9): float32 411 ms
against 540 ms for autodiff of the scanned cell; bfloat16 330 ms against 720 ms.

With ``dtype=bfloat16`` the forward and hidden-gradient dots take bf16 inputs (float32
accumulation); the weight-gradient dots, which contract over the batch, stay float32 because
XLA converts bf16 operands of that layout to float32 anyway.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from jaxtp.models.gru import GATES, gru_gates, hidden_dot

Array = jax.Array


def _cast(w: Array, dtype) -> Array:
    return w if dtype == jnp.float32 else w.astype(dtype)


def _weights(params: dict):
    """``(wi, bi, wh, bh_n)``: per-gate tuples (gate order r, z, n) of ``[in, H]``, ``[H]`` and
    ``[H, H]`` arrays, and ``bh_n [H]`` (the cotangent structure of the custom VJP)."""

    def per_gate(name):
        return tuple(params[f"{name}_{g}"] for g in GATES)

    return per_gate("input_kernel"), per_gate("input_bias"), per_gate("hidden_kernel"), params["hidden_bias_n"]


def _loop_weights(w, dtype):
    """The hidden kernels as one ``[H, 3H]`` matrix in the dot dtype, made once outside the loop."""
    wi, bi, wh, bh_n = w
    return wi, bi, _cast(jnp.concatenate(wh, -1), dtype), bh_n


def _step(w, h, x, dtype):
    """One step of the cell (``gru_gates``) on ``_loop_weights`` ``w``: its three hidden dots
    are one ``[H, 3H]`` dot, sliced. Returns ``(h', (r, z, n, hh_n))``."""
    wi, bi, wh, bh_n = w
    hh = hidden_dot(h, wh, dtype)  # [B, 3H]: one dot for the three gates (its backward is ours, not a pad)
    H = h.shape[-1]
    return gru_gates(h, x, wi, bi, (hh[..., :H], hh[..., H : 2 * H], hh[..., 2 * H :]), bh_n)


def _forward(w, h0, x, dtype, keep_gates: bool):
    """The forward scan: ``hs [T, B, H]``, plus every step's gates when ``keep_gates``."""
    wl = _loop_weights(w, dtype)

    def step(h, x_t):
        h_new, gates = _step(wl, h, x_t, dtype)
        return h_new, (h_new, gates) if keep_gates else h_new

    return jax.lax.scan(step, h0, x)[1]


@functools.partial(jax.custom_vjp, nondiff_argnums=(3,))
def _scan(w, h0, x, dtype):
    return _forward(w, h0, x, dtype, keep_gates=False)  # no gradient asked: no residuals written


def _scan_fwd(w, h0, x, dtype):
    hs, gates = _forward(w, h0, x, dtype, keep_gates=True)
    return hs, (w, h0, x, hs, gates)


def _scan_bwd(dtype, res, d_hs):
    (wi, bi, wh, bh_n), h0, x, hs, gates = res
    # [3H, H]: the three gates' hidden kernels, transposed and stacked once, so the hidden-state
    # gradient is one plain-layout dot of the concatenated gate gradients.
    wh_t = _cast(jnp.concatenate([k.T for k in wh]), dtype)
    wi_t = tuple(k.T for k in wi)
    h_prev = jnp.concatenate([h0[None], hs[:-1]])
    x1 = jnp.concatenate([x, jnp.ones(x.shape[:-1] + (1,), x.dtype)], -1)  # [x, 1]: one dot for kernel and bias
    H = h0.shape[-1]

    def step(carry, xs):
        dh, d_wi, d_wi_n, d_wh, d_bh_n = carry
        d_out, hp, x1_t, (r, z, n, hh_n) = xs
        dh = dh + d_out
        da_n = dh * (1.0 - z) * (1.0 - n * n)
        d_hh_n = da_n * r
        da_r = da_n * hh_n * r * (1.0 - r)
        da_z = dh * (hp - n) * z * (1.0 - z)
        d_gates = jnp.concatenate([da_r, da_z, d_hh_n], -1)  # [B, 3H]
        dh_prev = dh * z + hidden_dot(d_gates, wh_t, dtype)
        hp_t, x1_tt = hp.T, x1_t.T
        dx = da_r @ wi_t[0] + da_z @ wi_t[1] + da_n @ wi_t[2]
        carry = (dh_prev, d_wi + x1_tt @ d_gates, d_wi_n + x1_tt @ da_n, d_wh + hp_t @ d_gates, d_bh_n + d_hh_n.sum(0))
        return carry, dx

    n_in1 = x1.shape[-1]
    init = (
        jnp.zeros_like(h0),
        jnp.zeros((n_in1, 3 * H)),
        jnp.zeros((n_in1, H)),
        jnp.zeros((H, 3 * H)),
        jnp.zeros_like(bh_n),
    )
    (dh0, d_wi, d_wi_n, d_wh, d_bh_n), dx = jax.lax.scan(step, init, (d_hs, h_prev, x1, gates), reverse=True)
    d_wi1 = (d_wi[:, :H], d_wi[:, H : 2 * H], d_wi_n)  # the n columns of d_wi belong to hh_n, not a_n
    d_wh = tuple(d_wh[:, i * H : (i + 1) * H] for i in range(3))
    return (tuple(d[:-1] for d in d_wi1), tuple(d[-1] for d in d_wi1), d_wh, d_bh_n), dh0, dx


_scan.defvjp(_scan_fwd, _scan_bwd)


def gru_scan(params: dict, h0: Array, x: Array, dtype=jnp.float32) -> Array:
    """All hidden states ``[T, B, H]`` of a ``FusedGRUCell`` (its ``params``) run from carry
    ``h0 [B, H]`` over inputs ``x [T, B, in]`` (time-major)."""
    n_in, H = params["input_kernel_r"].shape
    if x.ndim != 3 or x.shape[-1] != n_in:
        raise ValueError(f"gru_scan: x must be [T, B, {n_in}] (time-major), got shape {tuple(x.shape)}")
    if h0.shape != (x.shape[1], H):
        raise ValueError(f"gru_scan: h0 must be [B, H] = {(x.shape[1], H)}, got shape {tuple(h0.shape)}")
    return _scan(_weights(params), h0, x, jnp.dtype(dtype))
