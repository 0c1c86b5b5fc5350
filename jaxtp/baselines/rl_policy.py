"""A trained rejax actor (SAC or PPO) as a ``jaxtp.controller.Controller``.

So the model-free agents play exactly the evaluation episodes, noise and J of every other
controller (``jaxtp.evaluate.evaluate_both``). Actions are deterministic: the mean of rejax's
action distribution, squashed (SAC: ``loc + scale * tanh(mean)``) or clipped (PPO) to the action
box as rejax does with its samples. Observations are normalized with the agent's running
statistics when it was trained with ``normalize_observations``.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, cast

import jax.numpy as jnp
from flax import linen as nn

from jaxtp.validation import check_shape

if TYPE_CHECKING:
    import distrax

RMS_EPS = 1e-8  # rejax's NormalizeObservationsMixin.normalize_obs


@dataclasses.dataclass(frozen=True)
class RejaxController:
    """Static part: the rejax actor module. Params: ``{"actor", "obs_mean" [8], "obs_var" [8]}``.

    ``squashed``: a tanh-squashed Gaussian (SAC) rather than a clipped Gaussian (PPO).
    """

    actor: nn.Module
    squashed: bool
    low: float
    high: float

    def init_carry(self, params: Any):
        return ()

    def act(self, params, carry, obs, target, key):
        """``obs [4]``, ``target [4]`` -> ``(u [2], carry)``; ``key`` is unused (deterministic)."""
        check_shape("obs", obs, (4,))
        check_shape("target", target, (4,))
        x = jnp.concatenate([obs, target])
        x = (x - params["obs_mean"]) / jnp.sqrt(params["obs_var"] + RMS_EPS)
        dist = self.actor.apply(params["actor"], x[None], method="_action_dist")
        dist = cast("distrax.Distribution", dist)  # (Flax types apply() loosely)
        mean = dist.mean()[0]
        if self.squashed:
            u = (self.high + self.low) / 2 + jnp.tanh(mean) * (self.high - self.low) / 2
        else:
            u = jnp.clip(mean, self.low, self.high)
        return u, carry


def controller(algo) -> RejaxController:
    """The controller of a rejax ``SAC`` or ``PPO`` instance (its actor, made hashable)."""
    low, high = (float(jnp.min(v)) for v in (algo.action_space.low, algo.action_space.high))
    actor = algo.actor.clone(action_range=(low, high))
    kinds = {c.__name__ for c in type(algo).__mro__} & {"SAC", "PPO"}  # subclasses count (rl_sac.SAC)
    if not kinds:
        raise ValueError(f"rejax algorithm must be SAC or PPO, got {type(algo).__name__}")
    squashed = "SAC" in kinds
    return RejaxController(actor=actor, squashed=squashed, low=low, high=high)


def controller_params(algo, train_state) -> dict:
    """The controller's numbers from a rejax train state (leading axes, e.g. seeds, carry over)."""
    params = train_state.actor_ts.params
    if getattr(algo, "normalize_observations", False):
        rms = train_state.obs_rms_state
        mean, var = rms.mean, rms.var
    else:
        kernel = params["params"]["features"]["Dense_0"]["kernel"]  # [..., 8, hidden]
        lead, dim = kernel.shape[:-2], kernel.shape[-2]
        mean, var = jnp.zeros(lead + (dim,)), jnp.full(lead + (dim,), 1.0 - RMS_EPS)
    return {"actor": params, "obs_mean": mean, "obs_var": var}
