"""The transition model over a teacher-forced sequence, feature-major, heads fused into the scan,
with a hand-written backward pass (Algorithm 2's hot path).

``sequence(params, h0 [H, B], x [T, in, B]) -> o [T, 8, B]``: at every step the GRU cell and
``TransitionModel.head`` (before the mu scale and the logvar bound, see ``outputs``), so only
the 8-wide head outputs leave the forward scan. The backward is one reverse ``lax.scan``: each
step takes ``dL/do_t [8, B]``, runs the head's and the cell's backward in feature-major layout
(every dot fast, see ``jaxtp.models.gru_fm``) and accumulates every weight gradient in the
loop carry. The residuals (the step's input carry, the gates and the head's hidden layer) are
stored in the dot dtype: bf16 halves the bytes written per step. ``x`` gets no gradient (in
Algorithm 2 it is recorded data).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from jaxtp.models.gru_fm import (
    GRUWeights,
    HeadWeights,
    dot_nt,
    gru_grads_to_params,
    gru_step,
    gru_step_bwd,
    gru_weights,
    head,
    head_bwd,
    head_grads_to_params,
    head_weights,
    leaky,
    pack,
    unpack,
)
from jaxtp.models.transition import LOGVAR_MAX, LOGVAR_MIN, OBS_DIM, soft_bound

Array = jax.Array


def weights(params: dict, dtype) -> tuple[GRUWeights, HeadWeights]:
    return gru_weights(params["cell"], dtype), head_weights(params, dtype)


def outputs(o: Array, delta_scale: float) -> tuple[Array, Array]:
    """Head outputs ``o [..., 8, B]`` -> ``(mu^dx [..., 4, B], logvar [..., 4, B])`` as
    ``TransitionModel.head`` returns them."""
    return delta_scale * o[..., :OBS_DIM, :], soft_bound(o[..., OBS_DIM:, :], LOGVAR_MIN, LOGVAR_MAX)


def _forward(params, h0, x, dtype, save: bool):
    gw, hw = weights(params, dtype)

    def step(h, x_t):
        h_new, _ = gru_step(gw, h, x_t, dtype)
        o, _ = head(hw, h_new, dtype)
        return h_new, ((o, pack(h, dtype)) if save else o)

    return jax.lax.scan(step, h0, x)


@functools.partial(jax.custom_vjp, nondiff_argnums=(3,))
def _sequence(params, h0, x, dtype):
    return _forward(params, h0, x, dtype, save=False)[1]


def _sequence_fwd(params, h0, x, dtype):
    h_last, (o, hp) = _forward(params, h0, x, dtype, save=True)
    return o, (params, x, pack(h_last, dtype), hp)


def _sequence_bwd(dtype, res, d_o):
    params, x, h_last, hp = res
    gw, hw = weights(params, dtype)
    H, D = gw.wh.shape[0], hw.w1.shape[1]
    n_in, n_out = x.shape[1], d_o.shape[1]

    def step(carry, xs):
        dh, h_t, (d_wi, d_bi, d_wh, d_bh_n, d_w1, d_b1, d_w2, d_b2) = carry
        d_o_t, hp_t, x_t = xs
        h_t, hp_t = unpack(h_t), unpack(hp_t)
        # the gates and the head's hidden layer are recomputed from the stored carries: a dot
        # costs less here than writing and reading them back (fresh buffers page-fault)
        _, a1_t = head(hw, h_t, dtype)
        _, g_t = gru_step(gw, hp_t, x_t, dtype)
        dh_head, da1 = head_bwd(hw, d_o_t, a1_t, dtype)
        dh_prev, d_gh, d_gi = gru_step_bwd(gw, dh + dh_head, hp_t, g_t, dtype)
        acc = (
            d_wi + dot_nt(x_t, d_gi),
            d_bi + d_gi.sum(1),
            d_wh + dot_nt(hp_t, d_gh, dtype),
            d_bh_n + d_gh[2 * H :].sum(1),
            d_w1 + dot_nt(h_t, da1, dtype),
            d_b1 + da1.sum(1),
            d_w2 + dot_nt(leaky(a1_t), d_o_t),
            d_b2 + d_o_t.sum(1),
        )
        return (dh_prev, xs[1], acc), None

    z = jnp.zeros
    acc0 = (z((n_in, 3 * H)), z(3 * H), z((H, 3 * H)), z(H), z((H, D)), z(D), z((D, n_out)), z(n_out))
    init = (jnp.zeros(h_last.shape, jnp.float32), h_last, acc0)
    (dh0, _, acc), _ = jax.lax.scan(step, init, (d_o, hp, x), reverse=True)
    d_wi, d_bi, d_wh, d_bh_n, d_w1, d_b1, d_w2, d_b2 = acc
    d_params = {"cell": gru_grads_to_params(d_wi, d_bi, d_wh, d_bh_n), **head_grads_to_params(d_w1, d_b1, d_w2, d_b2)}
    return d_params, dh0, None


_sequence.defvjp(_sequence_fwd, _sequence_bwd)


def sequence(params: dict, h0: Array, x: Array, dtype=jnp.float32) -> Array:
    """Head outputs ``o [T, 8, B]`` of ``TransitionModel`` params run teacher-forced from carry
    ``h0 [H, B]`` over inputs ``x [T, in, B]`` (time-major, feature-major)."""
    n_in, H = params["cell"]["input_kernel_r"].shape
    if x.ndim != 3 or x.shape[1] != n_in:
        raise ValueError(f"sequence: x must be [T, {n_in}, B] (feature-major), got shape {tuple(x.shape)}")
    if h0.shape != (H, x.shape[2]):
        raise ValueError(f"sequence: h0 must be [H, B] = {(H, x.shape[2])}, got shape {tuple(h0.shape)}")
    return _sequence(params, h0, x, jnp.dtype(dtype))


def warm_up(params: dict, x: Array, dtype=jnp.float32) -> tuple[Array, Array]:
    """Forward only, from a zero carry over ``x [L, in, B]``: ``(h_last [H, B], o_last [8, B])``
    (the head applied once, to the last state)."""
    gw, hw = weights(params, jnp.dtype(dtype))
    h0 = jnp.zeros((gw.wh.shape[0], x.shape[2]), jnp.float32)
    h_last, _ = jax.lax.scan(lambda h, x_t: (gru_step(gw, h, x_t, dtype)[0], None), h0, x)
    return h_last, head(hw, h_last, dtype)[0]
