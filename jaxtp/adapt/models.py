"""Sequence models the adapters read prediction errors from, behind one small interface.

A model is a hashable static object with ``init_carry()`` (``[H]``), ``advance(p, h, y, u)``
(one recurrent step on ``y [4]``, ``u [2]``, the control as the model takes it) and
``head(p, h) -> (mu [4], logvar [4])``: the predicted change ``y[t+1] - y[t]`` after
``advance`` has taken ``(y[t], u[t])``, and its log-variance.

``LearnedModel`` is the run's transition model upsilon (a GRU). ``PhysicsModel`` is the task's
own noise-free dynamics in that form, for tests of the estimator that must not depend on how
well a model has learned.
"""

from __future__ import annotations

import dataclasses
from typing import cast

import jax
import jax.numpy as jnp

from jaxtp import algorithms as alg
from jaxtp.config import TrainConfig
from jaxtp.models import TransitionModel


@dataclasses.dataclass(frozen=True)
class LearnedModel:
    """upsilon of a run (``cfg`` gives its architecture); params: the transition params."""

    cfg: TrainConfig

    @property
    def module(self) -> TransitionModel:
        return alg.transition_model(self.cfg)

    @property
    def hidden(self) -> int:
        return self.cfg.transition_hidden

    def init_carry(self):
        return jnp.zeros((self.hidden,), jnp.float32)

    def advance(self, p, h, y, u) -> jax.Array:
        return cast(jax.Array, self.module.apply({"params": p}, h, y, u, method=TransitionModel.advance))

    def head(self, p, h) -> tuple[jax.Array, jax.Array]:
        return cast(tuple[jax.Array, jax.Array], self.module.apply({"params": p}, h, method=TransitionModel.head))


@dataclasses.dataclass(frozen=True)
class PhysicsModel:
    """The noise-free plane dynamics as a recurrent predictor (no params: pass ``()``).

    Carry ``[6]``: the velocity of ``y[t]``, the acceleration acting on it and the acceleration
    ``kappa * u[t]`` queued for the next step. Predicts ``[dt v, dt a]`` (clipping ignored)."""

    dt: float = 0.02
    kappa: float = 5.0
    logvar: float = -12.0
    hidden: int = 6

    def init_carry(self):
        return jnp.zeros((6,), jnp.float32)

    def advance(self, p, h, y, u):
        return jnp.concatenate([y[2:4], h[4:6], self.kappa * u])

    def head(self, p, h):
        mu = self.dt * jnp.concatenate([h[0:2], h[2:4]])
        return mu, jnp.full((4,), self.logvar, jnp.float32)
