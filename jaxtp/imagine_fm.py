"""Algorithm 3's imagined rollout in feature-major layout (``[features, batch]``), for the bf16
path: every dot of the forward and of its gradient is in a fast XLA:CPU layout (see
``jaxtp.models.gru_fm``).

The loss and its random draws are ``jaxtp.algorithms.imagined_loss``'s: the same keys, the
same normal draws (drawn batch-major, then transposed), the same equations. Autodiff does the
elementwise work; the dots go through ``gru_fm.linear``, whose VJP is written for the layout.
The scanned step is rematerialized (``jax.checkpoint``): the backward recomputes a step's
activations from its carry instead of storing them, which is cheaper here than writing and
reading back fresh buffers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxtp.config import TrainConfig
from jaxtp.losses import policy_loss, target_gain
from jaxtp.models import transition_fm
from jaxtp.models.gru_fm import gru_step, head, leaky, linear
from jaxtp.models.policy import LOG_STD_MAX, LOG_STD_MIN

Array = jax.Array


def fm(a: Array) -> Array:
    """Batch-major ``[..., B, F]`` -> feature-major ``[..., F, B]``."""
    return jnp.swapaxes(a, -1, -2)


def policy_weights(params: dict, dtype):
    """``PolicyMLP`` params as ``linear`` pairs ``(w_t, w)``, column biases and the dot dtype:
    ``dtype`` for the hidden ``[P, P]`` layer, float32 for the 8-wide input layer and the heads."""
    heads = params["_Heads_0"]
    w_out = jnp.concatenate([heads["mu"]["kernel"], heads["log_std"]["kernel"]], -1)
    b_out = jnp.concatenate([heads["mu"]["bias"], heads["log_std"]["bias"]])
    layers = [
        (params["Dense_0"]["kernel"], params["Dense_0"]["bias"], jnp.float32),
        (params["Dense_1"]["kernel"], params["Dense_1"]["bias"], dtype),
        (w_out, b_out, jnp.float32),
    ]
    return [(w.T, w, b[:, None], dt) for w, b, dt in layers]  # float32: their gradients accumulate


def policy(pw, x: Array, target: Array) -> tuple[Array, Array]:
    """``PolicyMLP``: ``x [4, B]``, ``target [4, B]`` -> ``(mu^u [2, B], log sigma^u [2, B])``."""
    z = jnp.concatenate([x, target])
    for i, (w_t, w, b, dt) in enumerate(pw):
        z = linear(w_t, w, z, dt) + b
        if i < len(pw) - 1:
            z = leaky(z)
    return jnp.tanh(z[:2]), jnp.clip(z[2:], LOG_STD_MIN, LOG_STD_MAX)


def noise(keys: Array, n: int) -> tuple[Array, Array]:
    """Per-step action and transition noise ``[r, 2, n]``, ``[r, 4, n]``: the draws of
    ``imagined_loss``'s ``sample_action(k_u, ...)`` and ``sample_next(k_x, ...)``."""

    def draw(k):
        k_u, k_x = jax.random.split(k)
        return fm(jax.random.normal(k_u, (n, 2))), fm(jax.random.normal(k_x, (n, 4)))

    return jax.vmap(draw)(keys)


def imagine(policy_params, transition_params, cfg: TrainConfig, h: Array, x_hat: Array, target: Array, keys):
    """``r`` imagined steps from carry ``h [H, n]`` and state ``x_hat [4, n]`` against the
    recorded ``target [r, 4, n]``; ``keys [r]`` the per-step keys. Returns ``x_seq [r, 4, n]``."""
    dtype = jnp.dtype(cfg.matmul_dtype)
    pw = policy_weights(policy_params, dtype)
    gw, hw = transition_fm.weights(transition_params, dtype)
    eps_u, eps_x = noise(keys, x_hat.shape[1])

    def step(carry, xs):
        h, x = carry
        tgt, e_u, e_x = xs
        mu_u, log_std = policy(pw, x, tgt)
        u = jnp.clip(mu_u + jnp.exp(log_std) * e_u, -cfg.u_max, cfg.u_max) if cfg.imagine_sample_policy else mu_u
        h, _ = gru_step(gw, h, jnp.concatenate([x, u]), dtype)
        mu, logvar = transition_fm.outputs(head(hw, h, dtype)[0], cfg.delta_scale)
        x = x + mu
        if cfg.imagine_sample_transition:
            x = x + jnp.exp(0.5 * logvar) * e_x
        return (h, x), x

    return jax.lax.scan(jax.checkpoint(step, prevent_cse=False), (h, x_hat), (target, eps_u, eps_x))[1]


def imagined_loss(policy_params, transition_params, cfg: TrainConfig, win, k_first, k_steps, warm=None):
    """The loss of ``imagined_loss`` on windows ``win`` (``[n, w+r+1, ...]``) given its keys;
    ``warm``: the warm-ups ``(h [n, H], mu [n, 4], logvar [n, 4])`` when already computed."""
    w, r = cfg.warmup_steps, cfg.unroll_steps
    obs, target = jnp.swapaxes(win.obs, 0, 1), jnp.swapaxes(win.target, 0, 1)  # [w+r+1, n, 4]
    if warm is None:
        warm = warm_up(transition_params, cfg, win)
    h, mu, logvar = jax.lax.stop_gradient(warm)
    x_hat = obs[w - 1] + mu
    if cfg.imagine_sample_transition:
        x_hat = x_hat + jnp.exp(0.5 * logvar) * jax.random.normal(k_first, x_hat.shape, x_hat.dtype)
    keys = jax.random.split(k_steps, r)
    x_seq = imagine(policy_params, transition_params, cfg, fm(h), fm(x_hat), fm(target[w : w + r]), keys)
    return policy_loss(fm(x_seq), target[w + 1 : w + r + 1], target_gain(cfg.velocity_gain))


def warm_up(transition_params, cfg: TrainConfig, win) -> tuple[Array, Array, Array]:
    """Teacher-forced warm-up on the first ``w`` recorded steps of windows ``win``: batch-major
    ``(h [n, H], mu [n, 4], logvar [n, 4])``."""
    w = cfg.warmup_steps
    x = fm(jnp.concatenate([win.obs[:, :w], win.action[:, :w]], -1).swapaxes(0, 1))  # [w, 6, n]
    h, o = transition_fm.warm_up(transition_params, x, jnp.dtype(cfg.matmul_dtype))
    mu, logvar = transition_fm.outputs(o, cfg.delta_scale)
    return fm(h), fm(mu), fm(logvar)
