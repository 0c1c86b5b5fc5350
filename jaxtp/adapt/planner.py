"""The general adapter: a residual head on upsilon, fitted online, and gradient MPC through the
adapted model (the "planning mode").

Residual: ``mu^dx += phi^T W`` with features ``phi = [h; u; 1]`` (``h [H]`` the GRU state after
taking ``(y, u)``), ``W [H+3, 4]`` updated every step by recursive least squares with
forgetting ``lam`` from the newest prediction error (``P`` starts at ``p0 * I``; its trace is
capped so it cannot wind up while nothing is learned). It assumes nothing about the
perturbation.

Planning: every step, ``r`` (the paper's 20) actions are optimised by ``iterations`` Adam steps
on ``z`` (``u = u_max tanh z``) through the mean prediction of the adapted model from the
current GRU state and observation, minimising ``sum_j sqrt(|x_hat_j - target_j|^2 + eps^2)``
over the positions (J's summands; the targets extrapolated with their velocity). The plan is
warm-started from pi acting in the same imagination; the first action is played. With
``adapt=False`` the residual stays zero: at gamma = 0 this is the paper's model used for control.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxtp.adapt.agents import base_action
from jaxtp.adapt.models import LearnedModel
from jaxtp.config import TrainConfig


@dataclasses.dataclass(frozen=True)
class PlannerSettings:
    horizon: int = 20  # r
    iterations: int = 8  # Adam steps per control step
    lr: float = 0.3
    eps: float = 0.01  # smoothing of the distance at 0
    forgetting: float = 0.995  # residual RLS
    p0: float = 10.0  # initial P = p0 * I
    max_trace_per_dim: float = 10.0


class Residual(struct.PyTreeNode):
    W: jax.Array  # [H+3, 4]
    P: jax.Array  # [H+3, H+3]


class PlanCarry(struct.PyTreeNode):
    residual: Residual
    h: jax.Array  # [H] GRU state after the episode's inputs so far
    y_prev: jax.Array  # [4]
    phi_prev: jax.Array  # [H+3] features of the prediction of the current observation
    mu_prev: jax.Array  # [4] the base model's prediction of it (without the residual)
    valid: jax.Array  # [] bool


def features(h, u):
    return jnp.concatenate([h, u, jnp.ones((1,), h.dtype)])


def rls(res: Residual, phi, err, s: PlannerSettings) -> Residual:
    """One RLS step of ``W`` on the error ``err [4]`` of the prediction with features ``phi``."""
    Pphi = res.P @ phi
    gain = Pphi / (s.forgetting + phi @ Pphi)
    W = res.W + gain[:, None] * err[None, :]
    P = (res.P - gain[:, None] * Pphi[None, :]) / s.forgetting
    P = 0.5 * (P + P.T)
    cap = s.max_trace_per_dim * P.shape[0]
    P = P * jnp.minimum(1.0, cap / jnp.maximum(jnp.trace(P), 1e-12))
    return Residual(W=W, P=P)


@dataclasses.dataclass(frozen=True)
class PlanningAgent:
    """Gradient MPC through upsilon (+ the online residual when ``adapt``); params as
    ``MapAgent``'s (``policy``, ``transition``)."""

    cfg: TrainConfig
    adapt: bool = True
    settings: PlannerSettings = PlannerSettings()

    @property
    def model(self) -> LearnedModel:
        return LearnedModel(self.cfg)

    def _dim(self):
        return self.model.hidden + 3

    def init_carry(self, params):
        d = self._dim()
        res = Residual(W=jnp.zeros((d, 4), jnp.float32), P=self.settings.p0 * jnp.eye(d, dtype=jnp.float32))
        z = jnp.zeros
        return PlanCarry(res, self.model.init_carry(), z((4,)), z((d,)), z((4,)), jnp.array(False))

    def new_episode(self, params, carry):
        fresh = self.init_carry(params)
        return fresh.replace(residual=carry.residual)

    def estimate(self, params, carry):
        return jnp.eye(2, dtype=jnp.float32)  # no map estimate: the map error shows I vs the true map

    def _predict(self, tp, res, h, x, u):
        h = self.model.advance(tp, h, x, u)
        mu, _ = self.model.head(tp, h)
        return h, mu + features(h, u) @ res.W

    def _imagine(self, params, res, h, y, us):
        def step(c, u):
            h, x = c
            h, mu = self._predict(params["transition"], res, h, x, u)
            return (h, x + mu), x + mu

        return jax.lax.scan(step, (h, y), us)[1]  # [r, 4]

    def act(self, params, carry, obs, target, key):
        s, u_max = self.settings, self.cfg.u_max
        res = carry.residual
        if self.adapt:
            err = (obs - carry.y_prev) - (carry.mu_prev + carry.phi_prev @ res.W)
            new = rls(res, carry.phi_prev, err, s)
            ok = carry.valid & jnp.all(jnp.isfinite(new.W))
            res = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, res)
        steps = jnp.arange(1, s.horizon + 1, dtype=jnp.float32)[:, None]
        goals = target[None, :2] + steps * self.cfg.dt * target[None, 2:]  # [r, 2]

        def warm(c, _):  # pi in imagination
            h, x = c
            u = base_action(self.cfg, "policy", params, x, target, key)
            h, mu = self._predict(params["transition"], res, h, x, u)
            return (h, x + mu), u

        _, u0 = jax.lax.scan(warm, (carry.h, obs), None, length=s.horizon)
        z0 = jnp.arctanh(jnp.clip(u0 / u_max, -0.95, 0.95))

        def cost(z):
            xs = self._imagine(params, res, carry.h, obs, u_max * jnp.tanh(z))
            return jnp.sum(jnp.sqrt(jnp.sum((xs[:, :2] - goals) ** 2, -1) + s.eps**2))

        opt = optax.adam(s.lr)

        def descend(c, _):
            z, st = c
            g = jax.grad(cost)(z)
            upd, st = opt.update(g, st, z)
            return (jnp.asarray(optax.apply_updates(z, upd)), st), None

        (z, _), _ = jax.lax.scan(descend, (z0, opt.init(z0)), None, length=s.iterations)
        z = jnp.where(cost(z) <= cost(z0), z, z0)  # never worse than pi's plan (in imagination)
        u = u_max * jnp.tanh(z[0])
        h = self.model.advance(params["transition"], carry.h, obs, u)
        mu, _ = self.model.head(params["transition"], h)
        return u, PlanCarry(res, h, obs, features(h, u), mu, jnp.array(True))
