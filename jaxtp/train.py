"""Algorithm 1: play, remember, update upsilon (Algorithm 2), update pi (Algorithm 3).

``train_iteration(cfg, state) -> (state, metrics)`` advances the whole training state by one
iteration and is jitted once per config and loss hook (``jit_iteration``). ``make_train(cfg)`` gives
PureJaxRL's ``train(key) -> (state, metrics [I])`` (a ``lax.scan`` over iterations), so seeds
vmap: ``jax.vmap(make_train(cfg))(keys)``.

Every random draw of iteration ``i`` comes from ``fold_in(state.key, i)``, so a resumed run
reproduces an uninterrupted one exactly.

``loss_hook`` (default None) is an explicit, static hook on both models' losses, used by the
runner for test-only fault injection (``jaxtp.run.faults``): ``loss_hook(model, loss, iteration)
-> loss`` with ``model`` ``"transition"`` or ``"policy"`` and the traced 1-based iteration in
progress. It must be hashable: it is part of ``jit_iteration``'s cache key.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxtp import algorithms as alg
from jaxtp import memory as mem
from jaxtp import warm_cache
from jaxtp.config import TrainConfig
from jaxtp.envs import plane
from jaxtp.evaluate import evaluate_both, evaluation_episodes, evaluation_key, policy_controller
from jaxtp.rollout import rollout
from jaxtp.sharding import constrain_batch, place_seeds

LossHook = Callable[[str, jax.Array, jax.Array], jax.Array]  # (model, loss, iteration) -> loss


class TrainState(struct.PyTreeNode):
    transition_params: chex.ArrayTree
    policy_params: chex.ArrayTree
    transition_opt: optax.OptState
    policy_opt: optax.OptState
    memory: mem.Memory
    key: chex.PRNGKey  # the run's root key; iteration i uses fold_in(key, i)
    iteration: jax.Array  # [] int32, iterations completed


def optimizer(lr: float, cfg: TrainConfig) -> optax.GradientTransformation:
    """Adam (with optional global-norm clipping); non-finite gradients skip the update."""
    tx = optax.adam(lr)
    if cfg.grad_clip > 0:
        tx = optax.chain(optax.clip_by_global_norm(cfg.grad_clip), tx)
    # Never let a non-finite update through; the runner stops after cfg.max_bad_updates in a row.
    return optax.apply_if_finite(tx, max_consecutive_errors=2**30)


def init_train_state(cfg: TrainConfig, key: chex.PRNGKey) -> TrainState:
    """Fresh parameters (from ``key``), empty memory, iteration 0."""
    k_t, k_p = jax.random.split(jax.random.fold_in(key, 0x5EED))
    tmodel, pmodel = alg.transition_model(cfg), alg.policy_model(cfg)
    y, u = jnp.zeros((1, 4)), jnp.zeros((1, 2))
    t_params = tmodel.init(k_t, tmodel.initialize_carry((1,)), y, u)["params"]
    p_params = pmodel.init(k_p, pmodel.initialize_carry((1,)), y, y)["params"]
    return TrainState(
        transition_params=t_params,
        policy_params=p_params,
        transition_opt=optimizer(cfg.transition_lr, cfg).init(t_params),
        policy_opt=optimizer(cfg.policy_lr, cfg).init(p_params),
        memory=mem.init_memory(cfg.memory_size, cfg.episode_steps),
        key=key,
        iteration=jnp.zeros((), jnp.int32),
    )


def seed_keys(cfg: TrainConfig, n_seeds: int) -> jax.Array:
    """``[max(n_seeds, 1), 2]`` keys: seed ``i`` of a run is ``cfg.seed + i``, so a multi-seed run
    equals single-seed runs."""
    return jnp.stack([jax.random.PRNGKey(cfg.seed + i) for i in range(max(n_seeds, 1))])


def initial_state(cfg: TrainConfig, n_seeds: int) -> TrainState:
    """The state a run starts from: one ``TrainState`` (``n_seeds == 0``) or ``n_seeds`` of them
    stacked on a leading seed axis (placed on the devices); also the template a saved run is read into."""
    keys = seed_keys(cfg, n_seeds)
    if n_seeds:
        return place_seeds(jax.vmap(lambda k: init_train_state(cfg, k))(keys))
    return init_train_state(cfg, keys[0])


def play_episodes(cfg: TrainConfig, policy_params, key) -> mem.Episodes:
    """Algorithm 1, line 7: ``E`` training episodes with ``u ~ pi(y, target)``, vmapped."""
    env = cfg.env_params()
    k_reset, k_roll = jax.random.split(key)
    _, states = jax.vmap(plane.reset, in_axes=(0, None))(jax.random.split(k_reset, cfg.episodes_per_iteration), env)
    ctrl = policy_controller(cfg, deterministic=False)
    keys = jax.random.split(k_roll, cfg.episodes_per_iteration)
    traj = jax.vmap(rollout, in_axes=(0, None, None, None, 0))(keys, ctrl, policy_params, env, states)
    return mem.Episodes(obs=traj.obs, target=traj.target, action=jnp.clip(traj.action, -cfg.u_max, cfg.u_max))


def _global_norm(tree):
    return jnp.sqrt(sum(jnp.sum(jnp.square(g)) for g in jax.tree.leaves(tree)))


def _update(loss_fn, params, opt_state, tx, key):
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, key)
    # A non-finite loss discards the update even when its gradients happen to be finite.
    grads = jax.tree.map(lambda g: jnp.where(jnp.isfinite(loss), g, jnp.nan), grads)
    updates, opt_state = tx.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, loss, aux, _global_norm(grads)


def _hooked(loss, model: str, loss_hook: LossHook | None, state: TrainState):
    """``loss`` through ``loss_hook`` in the iteration in progress (``state.iteration + 1``)."""
    return loss if loss_hook is None else loss_hook(model, loss, state.iteration + 1)


def update_transition(cfg: TrainConfig, state: TrainState, key, loss_hook: LossHook | None = None):
    """Algorithm 2: ``n_upsilon`` Adam steps, each on ``N_upsilon`` episodes from memory."""
    tx = optimizer(cfg.transition_lr, cfg)

    def batch(carry, k):
        params, opt = carry
        k_s, k_l = jax.random.split(k)
        episodes = constrain_batch(mem.sample(k_s, state.memory, cfg.transition_batch_size), cfg.data_parallel)

        def loss_fn(p, kk):
            loss, mse = alg.transition_loss(p, cfg, episodes, kk)
            return _hooked(loss, "transition", loss_hook, state), mse

        params, opt, loss, mse, gnorm = _update(loss_fn, params, opt, tx, k_l)
        return (params, opt), (loss, mse, gnorm)

    keys = jax.random.split(key, cfg.transition_batches)
    (params, opt), (loss, mse, gnorm) = jax.lax.scan(batch, (state.transition_params, state.transition_opt), keys)
    return state.replace(transition_params=params, transition_opt=opt), {
        "transition_loss": loss.mean(),
        "transition_train_mse": mse.mean(),
        "transition_grad_norm": gnorm.mean(),
    }


def update_policy(cfg: TrainConfig, state: TrainState, key, loss_hook: LossHook | None = None):
    """Algorithm 3: ``n_pi`` Adam steps of pi through imagined rollouts of the fixed upsilon."""
    tx = optimizer(cfg.policy_lr, cfg)
    t_params = state.transition_params
    # upsilon is fixed here: every stored episode's warm-ups once, not once per sampled rollout
    cache = warm_cache.compute(cfg, t_params, state.memory) if warm_cache.applies(cfg) else None

    def batch(carry, k):
        params, opt = carry
        k_s, k_l = jax.random.split(k)
        idx = mem.sample_indices(k_s, state.memory, cfg.policy_batch_size)
        episodes = constrain_batch(jax.tree.map(lambda buf: buf[idx], state.memory.data), cfg.data_parallel)
        warm = None if cache is None else warm_cache.gather(cache, idx)

        def loss_fn(p, kk):
            return _hooked(alg.imagined_loss(p, t_params, cfg, episodes, kk, warm), "policy", loss_hook, state), ()

        params, opt, loss, _, gnorm = _update(loss_fn, params, opt, tx, k_l)
        return (params, opt), (loss, gnorm)

    keys = jax.random.split(key, cfg.policy_batches)
    (params, opt), (loss, gnorm) = jax.lax.scan(batch, (state.policy_params, state.policy_opt), keys)
    return state.replace(policy_params=params, policy_opt=opt), {
        "policy_loss": loss.mean(),
        "policy_grad_norm": gnorm.mean(),
    }


def evaluation_metrics(cfg: TrainConfig, state: TrainState) -> dict:
    """J of the deterministic policy on the 8-target task (stationary, moving), and upsilon's
    one-step and auto-regressive prediction MSE on those 16 evaluation episodes."""
    env = cfg.env_params().replace(rotation_deg=0.0)
    ctrl = policy_controller(cfg, deterministic=True)
    res = evaluate_both(evaluation_key(state), ctrl, state.policy_params, env)
    out = {f"J_{mode}": r.J for mode, r in res.items()}
    episodes = evaluation_episodes(res)
    one, ar, _ = alg.autoregressive_mse(state.transition_params, cfg, episodes, cfg.warmup_steps, cfg.ar_horizon)
    out["pred_mse_1step"], out["pred_mse_ar"] = one, ar
    return out


def optimizer_health(opt_state) -> dict:
    """``apply_if_finite`` counters: consecutive and total skipped (non-finite) updates."""
    return {"notfinite_count": opt_state.notfinite_count, "total_notfinite": opt_state.total_notfinite}


def train_iteration(cfg: TrainConfig, state: TrainState, loss_hook: LossHook | None = None) -> tuple[TrainState, dict]:
    """One iteration of Algorithm 1. Returns the new state and a dict of scalar metrics."""
    k = jax.random.fold_in(state.key, state.iteration)
    k_play, k_trans, k_pol = jax.random.split(k, 3)
    episodes = play_episodes(cfg, state.policy_params, k_play)
    state = state.replace(memory=mem.add(state.memory, episodes))
    state, m_trans = update_transition(cfg, state, k_trans, loss_hook)
    if cfg.policy_delay:  # iterations during which only upsilon learns (0 = the paper)

        def skip(st, _):
            return st, {"policy_loss": jnp.float32(jnp.nan), "policy_grad_norm": jnp.float32(0.0)}

        state, m_pol = jax.lax.cond(
            state.iteration >= cfg.policy_delay,
            functools.partial(update_policy, cfg, loss_hook=loss_hook),
            skip,
            state,
            k_pol,
        )
    else:
        state, m_pol = update_policy(cfg, state, k_pol, loss_hook)
    state = state.replace(iteration=state.iteration + 1)
    metrics = {**m_trans, **m_pol, **evaluation_metrics(cfg, state)}
    for name, opt in (("transition", state.transition_opt), ("policy", state.policy_opt)):
        for key, value in optimizer_health(opt).items():
            metrics[f"{name}_{key}"] = value
    return state, metrics


def jit_iteration(cfg: TrainConfig, n_seeds: int = 0, loss_hook: LossHook | None = None):
    """The jitted iteration for ``cfg`` (compiled once per config, seed count and loss hook: the
    hook is part of the cache key); ``n_seeds > 0`` vmaps it over a leading seed axis of the
    state. The input state is donated."""
    # iterations and max_bad_updates only steer the runner: a resumed run that extends them
    # reuses the compiled iteration.
    return _jit_iteration(dataclasses.replace(cfg, iterations=1, max_bad_updates=1), int(n_seeds), loss_hook)


@functools.lru_cache(maxsize=None)
def _jit_iteration(cfg: TrainConfig, n_seeds: int, loss_hook: LossHook | None):
    fn = functools.partial(train_iteration, cfg, loss_hook=loss_hook)
    if n_seeds:
        fn = jax.vmap(fn)
    return jax.jit(fn, donate_argnums=0)


def make_train(cfg: TrainConfig):
    """PureJaxRL-style ``train(key) -> (final_state, metrics)`` with metrics stacked ``[I]``."""

    def train(key):
        state = init_train_state(cfg, key)

        def body(s, _):
            return train_iteration(cfg, s)

        return jax.lax.scan(body, state, None, length=cfg.iterations)

    return train
