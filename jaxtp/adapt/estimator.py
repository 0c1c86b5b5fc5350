"""Online estimation of the action map from the transition model's prediction errors.

The model becomes ``upsilon(y, u @ A_hat)``: the agent's control is mapped by the estimate
``A_hat [2, 2]`` before the model sees it (row vectors, as the environment's
``u' = clip(u) @ R(gamma) @ A``), so ``A_hat`` estimates the whole map ``R(gamma) @ A``.
Nothing assumes a rotation: the four entries are estimated freely (an angle's gradient would
vanish at 180 degrees).

A control reaches the velocity two steps later, through the GRU's memory, so the prediction of
``y[t] - y[t-1]`` depends on ``A_hat`` through the last few inputs. The agent keeps a
``Window``: the model carry from ``k`` steps back and the last ``k`` ``(y, u)``. Every step
re-runs the model over the window with the current ``A_hat``; the newest prediction's residual
``r [4]`` and its Jacobian ``J [4, 4]`` w.r.t. ``vec(A_hat)`` (``jax.jacfwd``: 4 tangents) give
one recursive Gauss-Newton step on the NLL (RLS with forgetting, weights ``W = 1 / sigma^2``,
the model's predicted variance)::

    Lambda <- lam * Lambda + (1 - lam) * Lambda_0 + J^T W J
    vec(A_hat) <- vec(A_hat) + Lambda^-1 J^T W r          (step norm capped)

``Lambda_0`` (the information floor, ``prior_steps`` unit-control steps' worth) keeps
``Lambda`` invertible while the control is zero, so the estimate does not drift there. With
``reset_chi2 > 0`` a surprising step (``r^T W r`` above it) resets ``Lambda`` to the floor
first (covariance resetting), so a sudden change of the map is followed within a few steps.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct


@dataclasses.dataclass(frozen=True)
class EstimatorSettings:
    window: int = 4  # k: inputs re-run per step (a control shows in the velocity 2 steps later)
    forgetting: float = 0.97  # lam per step (memory ~ 1 / (1 - lam) steps)
    prior_steps: float = 0.2  # information floor, in steps of a unit control
    max_step: float = 1.0  # cap on the Frobenius norm of one update of A_hat
    min_singular: float = 0.2  # singular values of A_hat floored when inverting it
    control_gain: float = 0.1  # dt * kappa: scale of the control's effect on a velocity step
    reset_chi2: float = 0.0  # > 0: a step whose r^T W r exceeds this resets Lambda to the floor (0: never)


class MapEstimate(struct.PyTreeNode):
    A: jax.Array  # [2, 2] the estimated map (row-vector convention)
    info: jax.Array  # [4, 4] Lambda, the information about vec(A) (row-major)


class Window(struct.PyTreeNode):
    base: jax.Array  # [H] model carry before the window's first entry
    ys: jax.Array  # [k, 4] observations (oldest first)
    us: jax.Array  # [k, 2] clipped controls as the agent sent them (before A_hat)
    valid: jax.Array  # [k] bool, entries filled in this episode


def init_estimate(settings: EstimatorSettings) -> MapEstimate:
    return MapEstimate(A=jnp.eye(2, dtype=jnp.float32), info=jnp.zeros((4, 4), jnp.float32))


def init_window(model, settings: EstimatorSettings) -> Window:
    k = settings.window
    return Window(
        base=model.init_carry(),
        ys=jnp.zeros((k, 4), jnp.float32),
        us=jnp.zeros((k, 2), jnp.float32),
        valid=jnp.zeros((k,), bool),
    )


def run_window(model, tparams, window: Window, A):
    """The model over the window's valid entries with controls ``u @ A``: returns
    ``(hs [k, H], mu [4], logvar [4])``, the prediction after the newest entry."""

    def step(h, xs):
        y, u, ok = xs
        h_new = model.advance(tparams, h, y, u @ A)
        h = jnp.where(ok, h_new, h)
        return h, h

    h, hs = jax.lax.scan(step, window.base, (window.ys, window.us, window.valid))
    mu, logvar = model.head(tparams, h)
    return hs, mu, logvar


def update(settings: EstimatorSettings, model, tparams, est: MapEstimate, window: Window, y) -> MapEstimate:
    """One Gauss-Newton/RLS step from the newest transition ``window.ys[-1] -> y`` (no change
    when the window is empty, i.e. at an episode's first step)."""
    observed = y - window.ys[-1]

    def predict(theta):
        _, mu, logvar = run_window(model, tparams, window, theta.reshape(2, 2))
        return mu, (mu, logvar)

    theta = est.A.reshape(4)
    J, (mu, logvar) = jax.jacfwd(predict, has_aux=True)(theta)  # J [4 outputs, 4 entries]
    w = jnp.exp(-logvar)  # [4] inverse predicted variances
    r = observed - mu
    floor = settings.prior_steps * settings.control_gain**2 * jnp.mean(w[2:4])
    lam = settings.forgetting
    surprised = (settings.reset_chi2 > 0) & (jnp.sum(w * r * r) > settings.reset_chi2)
    prior_info = jnp.where(surprised, floor * jnp.eye(4), est.info)  # a surprise: forget what was learnt
    info = lam * prior_info + (1.0 - lam) * floor * jnp.eye(4) + J.T @ (w[:, None] * J)
    info = info + 1e-9 * floor * jnp.eye(4)  # so even the first solve is well posed
    delta = jnp.linalg.solve(info, J.T @ (w * r))
    norm = jnp.linalg.norm(delta)
    delta = delta * jnp.minimum(1.0, settings.max_step / jnp.maximum(norm, 1e-12))
    new = MapEstimate(A=(theta + delta).reshape(2, 2), info=info)
    ok = window.valid[-1] & jnp.all(jnp.isfinite(delta))
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, est)


def push(model, tparams, window: Window, A, y, u) -> Window:
    """Append ``(y, u)``; the entry falling out of the window is folded into ``base`` with the
    current estimate ``A``."""
    old_y, old_u, old_ok = window.ys[0], window.us[0], window.valid[0]
    full = window.valid.all()
    h = model.advance(tparams, window.base, old_y, old_u @ A)
    base = jnp.where(full & old_ok, h, window.base)
    roll = lambda a, new: jnp.concatenate([a[1:], new[None]], 0)  # noqa: E731
    return Window(base=base, ys=roll(window.ys, y), us=roll(window.us, u), valid=roll(window.valid, jnp.array(True)))


def safe_inverse(A, min_singular: float):
    """``A^-1`` with the singular values of ``A`` floored at ``min_singular`` ([2, 2])."""
    U, s, Vt = jnp.linalg.svd(A)
    s = jnp.maximum(s, min_singular)
    return (Vt.T / s) @ U.T


def to_box(u, u_max):
    """Scale ``u [2]`` into ``[-u_max, u_max]^2`` keeping its direction (clipping per
    coordinate would turn the mapped control)."""
    scale = jnp.maximum(1.0, jnp.max(jnp.abs(u)) / u_max)
    return u / scale


def relative_error(A_hat, M):
    """``|A_hat - M|_F / |M|_F`` over the last two axes."""
    return jnp.linalg.norm(A_hat - M, axis=(-2, -1)) / jnp.linalg.norm(M, axis=(-2, -1))
