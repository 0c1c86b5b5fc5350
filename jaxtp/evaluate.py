"""The paper's 8-target reaching evaluation (section "Results") for any controller and gamma.

Eight targets at distance 0.7, angles 0, 45, ..., 315 degrees, start ``[0, 0, 0, 0]`` (and zero
acceleration), ``T`` steps, stationary or moving clockwise on the circle. Per episode
``J = dt * sum_{t=1..T} |pos_t - target_t|`` with the true position. All eight episodes are
one vmapped scan; a gamma sweep is one more vmap, so it compiles once.

Also the learned policy as a controller (``policy_controller``) and a training state's fixed
evaluation key (``evaluation_key``), shared by the training metrics, the runner's LQR reference,
``scripts/evaluate.py`` and the report.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxtp.config import TrainConfig
from jaxtp.controller import Controller
from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.memory import Episodes
from jaxtp.models import PolicyController
from jaxtp.rollout import Trajectory, cost_J, rollout

if TYPE_CHECKING:
    from jaxtp.train import TrainState

N_TARGETS = 8


class EvalResult(struct.PyTreeNode):
    J: jax.Array  # [] mean over targets
    J_per_target: jax.Array  # [8]
    traj: Trajectory  # leading axis [8]


def eval_states(moving: bool, n: int = N_TARGETS) -> plane.EnvState:
    """The ``n`` evaluation start states (batched ``[n]``), all at the origin at rest."""
    motion = tg.eval_targets(moving, n)
    zeros = jnp.zeros((n, 2), jnp.float32)
    return plane.EnvState(pos=zeros, vel=zeros, acc=zeros, target=motion, time=jnp.zeros((n,), jnp.int32))


def _evaluate(key, controller: Controller, ctrl_params, env_params, moving: bool) -> EvalResult:
    states = eval_states(moving)
    keys = jax.random.split(key, N_TARGETS)
    traj = jax.vmap(rollout, in_axes=(0, None, None, None, 0))(keys, controller, ctrl_params, env_params, states)
    J = cost_J(traj, env_params.dt)
    return EvalResult(J=J.mean(), J_per_target=J, traj=traj)


@functools.partial(jax.jit, static_argnames=("controller", "moving"))
def evaluate(
    key: chex.PRNGKey, controller: Controller, ctrl_params: Any, env_params: plane.EnvParams, moving: bool
) -> EvalResult:
    """Run the 8 episodes of one condition (stationary or moving)."""
    return _evaluate(key, controller, ctrl_params, env_params, moving)


@functools.partial(jax.jit, static_argnames=("controller",))
def evaluate_both(key, controller: Controller, ctrl_params, env_params) -> dict[str, EvalResult]:
    """``{"stationary": EvalResult, "moving": EvalResult}`` with the same key for both."""
    return {
        "stationary": _evaluate(key, controller, ctrl_params, env_params, False),
        "moving": _evaluate(key, controller, ctrl_params, env_params, True),
    }


@functools.partial(jax.jit, static_argnames=("controller",))
def gamma_sweep(key, controller: Controller, ctrl_params, env_params, gammas_deg: jax.Array) -> dict[str, jax.Array]:
    """J per target for every rotation in ``gammas_deg [G]``: ``{"stationary": [G, 8], "moving": [G, 8]}``.

    One compiled program (vmapped over gamma), not a loop."""

    def at(gamma):
        p = env_params.replace(rotation_deg=gamma)
        return {
            "stationary": _evaluate(key, controller, ctrl_params, p, False).J_per_target,
            "moving": _evaluate(key, controller, ctrl_params, p, True).J_per_target,
        }

    return jax.vmap(at)(jnp.asarray(gammas_deg, jnp.float32))


def sweep_gammas(step_deg: float = 15.0) -> jax.Array:
    """-180 .. 180 inclusive in ``step_deg`` steps (25 angles for 15 degrees)."""
    n = int(round(360.0 / step_deg))
    # float64 then float32, so the angles are exact (float32 linspace gives -59.99999...).
    return jnp.asarray(np.linspace(-180.0, 180.0, n + 1), jnp.float32)


def evaluation_episodes(results: dict[str, EvalResult]) -> Episodes:
    """The 16 evaluation episodes of ``{"stationary", "moving"}`` results, stationary first:
    ``obs [16, T+1, 4]``, ``target [16, T+1, 4]``, ``action [16, T, 2]``."""
    trajs = [results["stationary"].traj, results["moving"].traj]
    return Episodes(
        obs=jnp.concatenate([t.obs for t in trajs]),
        target=jnp.concatenate([t.target for t in trajs]),
        action=jnp.concatenate([t.action for t in trajs]),
    )


def policy_controller(cfg: TrainConfig, deterministic: bool) -> PolicyController:
    """``cfg``'s policy as a ``Controller`` (params: the policy's Flax params); ``deterministic``
    plays the mean action."""
    return PolicyController(cfg.policy_arch, cfg.policy_hidden, deterministic, cfg.u_max)


def evaluation_key(state: TrainState) -> jax.Array:
    """The fixed key of a training state's 8-target evaluation (the same noise every iteration,
    and for the LQR reference)."""
    return evaluation_key_of_root(state.key)


def evaluation_key_of_root(root_key: jax.Array) -> jax.Array:
    """``evaluation_key`` of a run whose root key (``TrainState.key``) is ``root_key``: for
    ``scripts/train.py --seed s``, ``jax.random.PRNGKey(s)``."""
    return jax.random.fold_in(root_key, 0xE7A1)
