"""Agents of the adaptation protocol as ``jaxtp.controller.Controller``s whose carry holds the
adapter's state, so it can run on across the episodes of a block and across blocks.

``MapAgent(base, mode)``: a base controller ``v = base(y, target)`` (the run's policy pi, or the
LQR) acting through a map: ``u = box(v @ B)`` with

- ``mode="none"``:   ``B = I`` (no adaptation: the paper's agent, or the plain LQR);
- ``mode="oracle"``: ``B = M^-1``, the known true map ``M = R(gamma) @ A`` (``params["map"]``);
- ``mode="map"``:    ``B = A_hat^-1``, ``A_hat`` estimated online from upsilon's prediction
  errors (``jaxtp.adapt.estimator``); upsilon is the run's model, also for the LQR base.

``box`` scales ``u`` into ``[-u_max, u_max]^2`` keeping its direction. Params:
``{"policy": pi params, "transition": upsilon params, "K": [2, 4], "map": [2, 2]}``.

Besides the protocol's ``init_carry`` and ``act``, every agent has ``new_episode(params, carry)``
(the episode's memory is cleared, the adapter's state kept) and ``estimate(params, carry)``
(the current ``A_hat [2, 2]``: ``I`` without adaptation, ``M`` for the oracle).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import struct

from jaxtp.adapt import estimator as es
from jaxtp.adapt.models import LearnedModel, PhysicsModel
from jaxtp.baselines.lqr import lqr_action
from jaxtp.config import TrainConfig
from jaxtp.models import PolicyController

BASES = ("policy", "lqr")
MODES = ("none", "oracle", "map")


class MapCarry(struct.PyTreeNode):
    estimate: es.MapEstimate
    window: es.Window


def base_action(cfg: TrainConfig, base: str, params, obs, target, key):
    """The base controller's action ``[2]`` in ``[-u_max, u_max]^2``."""
    if base == "policy":
        ctrl = PolicyController(cfg.policy_arch, cfg.policy_hidden, True, cfg.u_max)
        return ctrl.act(params["policy"], ctrl.init_carry(params["policy"]), obs, target, key)[0]
    return lqr_action(params["K"], obs, target, cfg.u_max)


@dataclasses.dataclass(frozen=True)
class MapAgent:
    cfg: TrainConfig
    base: str = "policy"
    mode: str = "map"
    settings: es.EstimatorSettings = es.EstimatorSettings()
    physics: bool = False  # estimate with the task's exact dynamics instead of upsilon (tests only)

    def __post_init__(self):
        if self.base not in BASES or self.mode not in MODES:
            raise ValueError(f"MapAgent needs base in {BASES} and mode in {MODES}, got {self.base!r}, {self.mode!r}")
        if self.cfg.policy_arch != "mlp" and self.base == "policy":
            raise ValueError("adaptation needs a memoryless (mlp) policy; this run's policy is recurrent")

    @property
    def model(self):
        if self.physics:
            return PhysicsModel(self.cfg.dt, self.cfg.kappa)
        return LearnedModel(self.cfg)

    def init_carry(self, params):
        return MapCarry(es.init_estimate(self.settings), es.init_window(self.model, self.settings))

    def new_episode(self, params, carry):
        return carry.replace(window=es.init_window(self.model, self.settings))

    def estimate(self, params, carry):
        if self.mode == "oracle":
            return jnp.asarray(params["map"], jnp.float32)
        return carry.estimate.A

    def act(self, params, carry, obs, target, key):
        est = carry.estimate
        if self.mode == "map":
            est = es.update(self.settings, self.model, params["transition"], est, carry.window, obs)
        v = base_action(self.cfg, self.base, params, obs, target, key)
        if self.mode == "none":
            u = v
        else:
            inverse = es.safe_inverse(self.estimate(params, carry.replace(estimate=est)), self.settings.min_singular)
            u = es.to_box(v @ inverse, self.cfg.u_max)
        window = carry.window
        if self.mode == "map":
            window = es.push(
                self.model, params["transition"], window, est.A, obs, jnp.clip(u, -self.cfg.u_max, self.cfg.u_max)
            )
        return u, MapCarry(est, window)
