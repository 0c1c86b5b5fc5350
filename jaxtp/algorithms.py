"""Algorithms 2 and 3 of the paper's appendix as pure, jittable loss functions.

Arrays are time-major inside the scans: ``[time, batch, ...]``. Episodes come from memory as
``Episodes`` with ``obs [B, T+1, 4]``, ``target [B, T+1, 4]``, ``action [B, T, 2]``.
"""

from __future__ import annotations

from typing import cast

import jax
import jax.numpy as jnp

from jaxtp import imagine_fm
from jaxtp.config import TrainConfig
from jaxtp.losses import gaussian_nll, policy_loss, target_gain
from jaxtp.memory import Episodes
from jaxtp.models import TransitionModel, make_policy, sample_action, sample_next, transition_fm
from jaxtp.models.gru_scan import gru_scan


def transition_model(cfg: TrainConfig) -> TransitionModel:
    return TransitionModel(
        cfg.transition_hidden, cfg.transition_hidden, dtype=jnp.dtype(cfg.matmul_dtype), delta_scale=cfg.delta_scale
    )


def feature_major(cfg: TrainConfig) -> bool:
    """Whether the transition model's teacher-forced passes run feature-major (``[features,
    batch]``, ``jaxtp.models.transition_fm``): the bf16 path, whose dots are fast only in that
    layout. float32 keeps the batch-major path."""
    return cfg.matmul_dtype != "float32"


def feature_major_policy(cfg: TrainConfig) -> bool:
    """Whether Algorithm 3's imagination runs feature-major (``jaxtp.imagine_fm``): the bf16
    path with the MLP policy (a GRU policy keeps the batch-major path)."""
    return feature_major(cfg) and cfg.policy_arch == "mlp"


def policy_model(cfg: TrainConfig):
    return make_policy(cfg.policy_arch, cfg.policy_hidden)


def _tm(x):
    """``[B, L, ...] -> [L, B, ...]``."""
    return jnp.swapaxes(x, 0, 1)


def teacher_forced(model: TransitionModel, params, ys, us, h0=None) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Teacher-forced pass over a sequence (carry reset at its start unless ``h0`` is given).

    ``ys [L, B, 4]``, ``us [L, B, 2]`` (time-major) -> ``(h_last [B, H], mu [L, B, 4],
    logvar [L, B, 4])`` where ``mu[t]`` predicts ``y[t+1] - y[t]``. Only the GRU recurrence is
    scanned (``gru_scan``: the GRU cell's arithmetic with a hand-written backward pass); the
    heads are one dot over all hidden states."""
    if h0 is None:
        h0 = model.initialize_carry(ys.shape[1:2])
    hs = gru_scan(params["cell"], h0, jnp.concatenate([ys, us], -1), model.dtype)
    mu, logvar = model.apply({"params": params}, hs, method=TransitionModel.head)
    return hs[-1], cast(jax.Array, mu), cast(jax.Array, logvar)  # (Flax types apply() loosely)


def warm_up(model: TransitionModel, params, ys, us) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Teacher-forced warm-up that only needs the last prediction: ``(h_last [B, H],
    mu [B, 4], logvar [B, 4])`` predicting ``y[L] - y[L-1]`` (heads applied once, not per step)."""
    v = {"params": params}

    def advance(h, yu):
        return model.apply(v, h, *yu, method=TransitionModel.advance), None

    h_last, _ = jax.lax.scan(advance, model.initialize_carry(ys.shape[1:2]), (ys, us))
    mu, logvar = model.apply(v, h_last, method=TransitionModel.head)
    return cast(jax.Array, h_last), cast(jax.Array, mu), cast(jax.Array, logvar)  # (Flax types apply() loosely)


def windows(episodes: Episodes, starts, length: int) -> Episodes:
    """Cut ``length``-step windows at ``starts [B, R]`` from each episode -> ``[B * R, ...]``
    with ``obs``/``target`` of ``length + 1`` steps and ``action`` of ``length``."""
    B, R = starts.shape
    idx = starts[..., None] + jnp.arange(length + 1)  # [B, R, L+1]

    def take(a, i):
        return jax.vmap(lambda ep, ii: ep[ii])(a, i).reshape((B * R,) + i.shape[2:] + a.shape[2:])

    return Episodes(
        obs=take(episodes.obs, idx), target=take(episodes.target, idx), action=take(episodes.action, idx[..., :-1])
    )


def transition_loss(params, cfg: TrainConfig, episodes: Episodes, key):
    """Algorithm 2's loss: mean one-step NLL over all steps of the batch. Returns
    ``(loss, mse)`` where ``mse`` is the teacher-forced one-step squared error of the mean."""
    if cfg.transition_window:
        B, T = episodes.action.shape[:2]
        starts = jax.random.randint(key, (B, 1), 0, T - cfg.transition_window + 1)
        episodes = windows(episodes, starts, cfg.transition_window)
    ys, us = _tm(episodes.obs[:, :-1]), _tm(episodes.action)
    y_next = _tm(episodes.obs[:, 1:])
    if feature_major(cfg):  # [T, 4, B]: the loss is a mean over every axis, so the layout does not matter
        ys, us, y_next = (jnp.swapaxes(a, 1, 2) for a in (ys, us, y_next))
        mu, logvar = _teacher_forced_fm(params, cfg, ys, us)
    else:
        _, mu, logvar = teacher_forced(transition_model(cfg), params, ys, us)
    mean = ys + mu
    return gaussian_nll(mean, logvar, y_next, cfg.nll_eps), jnp.mean((mean - y_next) ** 2)


def _teacher_forced_fm(params, cfg: TrainConfig, ys, us):
    """``teacher_forced`` feature-major: ``ys [L, 4, B]``, ``us [L, 2, B]`` -> ``(mu, logvar)``
    ``[L, 4, B]`` (``jaxtp.models.transition_fm``)."""
    h0 = jnp.zeros((cfg.transition_hidden, ys.shape[2]), jnp.float32)
    o = transition_fm.sequence(params, h0, jnp.concatenate([ys, us], 1), cfg.matmul_dtype)
    return transition_fm.outputs(o, cfg.delta_scale)


def rollout_starts(cfg: TrainConfig, key, batch: int):
    """Rollout offsets ``[B, R]``: the paper's ``k * w`` grid, or ``policy_rollouts`` random ones."""
    if cfg.policy_rollouts:
        hi = cfg.episode_steps - cfg.warmup_steps - cfg.unroll_steps + 1
        return jax.random.randint(key, (batch, cfg.policy_rollouts), 0, hi)
    return jnp.broadcast_to(jnp.asarray(cfg.rollout_starts, jnp.int32), (batch, len(cfg.rollout_starts)))


def rollout_warm_up(transition_params, cfg: TrainConfig, win: Episodes):
    """upsilon's teacher-forced warm-up on the first ``w`` recorded steps of rollout windows
    ``win [n, >= w+1, ...]``: ``(h [n, H], mu [n, 4], logvar [n, 4])`` predicting step ``w``."""
    if feature_major_policy(cfg):
        return imagine_fm.warm_up(transition_params, cfg, win)
    w = cfg.warmup_steps
    return warm_up(transition_model(cfg), transition_params, _tm(win.obs)[:w], _tm(win.action)[:w])


def imagined_loss(policy_params, transition_params, cfg: TrainConfig, episodes: Episodes, key, warm=None):
    """Algorithm 3's loss: warm both models up on ``w`` recorded steps, then let ``pi`` act on
    the imagined state for ``r`` steps while ``upsilon`` predicts; compare every imagined state
    with the recorded target of its step. Gradients reach ``pi`` through ``upsilon``.

    ``warm``: the rollouts' ``rollout_warm_up`` when already computed (``jaxtp.warm_cache``);
    the loss is the same bit for bit."""
    w, r = cfg.warmup_steps, cfg.unroll_steps
    k_start, k_first, k_steps = jax.random.split(key, 3)
    B = episodes.obs.shape[0]
    win = windows(episodes, rollout_starts(cfg, k_start, B), w + r)  # [B*R, w+r+1, ...]
    if feature_major_policy(cfg):
        return imagine_fm.imagined_loss(policy_params, transition_params, cfg, win, k_first, k_steps, warm)
    obs, target = _tm(win.obs), _tm(win.target)
    pmodel = policy_model(cfg)
    tmodel, tv, pv = transition_model(cfg), {"params": transition_params}, {"params": policy_params}
    n = obs.shape[1]

    # Warm-up of upsilon on recorded (y, u): independent of pi, so no gradient is needed.
    if warm is None:
        warm = rollout_warm_up(transition_params, cfg, win)
    h, mu, logvar = jax.lax.stop_gradient(warm)
    x_hat = sample_next(k_first, obs[w - 1], mu, logvar, cfg.imagine_sample_transition)

    p_carry = pmodel.initialize_carry((n,))
    if cfg.policy_arch != "mlp":  # a recurrent policy warms up on (y, target) too

        def warm_policy(c, xs):
            c, _ = pmodel.apply(pv, c, *xs)
            return c, None

        p_carry, _ = jax.lax.scan(warm_policy, p_carry, (obs[:w], target[:w]))

    def imagine(carry, xs):
        h, p_carry, x_hat = carry
        tgt, k = xs
        k_u, k_x = jax.random.split(k)
        p_carry, (mu_u, log_std) = pmodel.apply(pv, p_carry, x_hat, tgt)
        u = sample_action(k_u, mu_u, log_std, cfg.u_max, not cfg.imagine_sample_policy)
        h, (mu, logvar) = tmodel.apply(tv, h, x_hat, u)
        x_next = sample_next(k_x, x_hat, mu, logvar, cfg.imagine_sample_transition)
        return (h, p_carry, x_next), x_next

    keys = jax.random.split(k_steps, r)
    _, x_seq = jax.lax.scan(imagine, (h, p_carry, x_hat), (target[w : w + r], keys))  # [r, n, 4]
    return policy_loss(x_seq, target[w + 1 : w + r + 1], target_gain(cfg.velocity_gain))


def autoregressive_mse(transition_params, cfg: TrainConfig, episodes: Episodes, warmup: int, horizon: int):
    """Prediction quality on recorded episodes ``[B, T+1, ...]``: returns ``(one_step_mse,
    ar_mse, ar_pred [horizon, B, 4])``. The AR prediction warms up (teacher-forced) on
    ``warmup`` steps, then feeds its own mean predictions back for ``horizon`` steps, given the
    recorded actions."""
    model = transition_model(cfg)
    v = {"params": transition_params}
    ys, us, y_next = _tm(episodes.obs[:, :-1]), _tm(episodes.action), _tm(episodes.obs[:, 1:])
    if feature_major(cfg):  # the numerics Algorithm 2 trains with
        fm = lambda a: jnp.swapaxes(a, 1, 2)  # noqa: E731
        mu_all, _ = _teacher_forced_fm(transition_params, cfg, fm(ys), fm(us))
        one_step = jnp.mean((fm(ys) + mu_all - fm(y_next)) ** 2)
    else:
        _, mu_all, _ = teacher_forced(model, transition_params, ys, us)
        one_step = jnp.mean((ys + mu_all - y_next) ** 2)
    h, mu, _ = warm_up(model, transition_params, ys[:warmup], us[:warmup])
    x0 = ys[warmup - 1] + mu

    def step(carry, u):
        h, x = carry
        h, (mu, _) = model.apply(v, h, x, u)
        return (h, x + mu), x

    _, preds = jax.lax.scan(step, (h, x0), us[warmup : warmup + horizon])
    truth = ys[warmup : warmup + horizon]
    return one_step, jnp.mean((preds - truth) ** 2), preds
