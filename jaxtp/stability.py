"""Local linear analysis of a controller on the plane task, for the rotation robustness of
issue 12 item 4.

A deterministic controller ``u = c(y, x_target)`` is linearized at an observation: its **gain**
``G = du/dy [2, 4]`` (``G[:, :2]`` w.r.t. the position error, ``G[:, 2:]`` w.r.t. the velocity;
the target held fixed). With the task's own update (``jaxtp.envs.plane.step``, old values on the
right, so a control reaches the position three steps later) and no clipping, the error
``z = [x - g, v, a]`` of a stationary target evolves as ``z' = A z`` with::

    A = [[I, dt I, 0   ],        x' = x + dt v
         [0, I,    dt I],        v' = v + dt a
         [κ Mᵀ G_x, κ Mᵀ G_v, 0]]  a' = κ (G [x - g; v]) @ M,   M = R(γ) @ action_map

The loop is stable where the spectral radius of ``A`` is below 1. The **stability margin** is
the smallest rotation, on each side of 0, at which it reaches 1 (the LQR's: about ±61°).
For the LQR (``G = -K``) the linearization is exact while no control saturates.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from jaxtp.controller import Controller
from jaxtp.envs import plane

NO_LOSS_DEG = 180.0  # the margin reported when the loop stays stable at every rotation on that side


def controller_gain(controller: Controller, params: Any, obs: jax.Array, target: jax.Array) -> jax.Array:
    """``du/dy [2, 4]`` of a deterministic, carry-free controller at ``obs [4]``, ``target [4]``
    (a recurrent one is linearized from its initial carry). Vmappable over ``obs`` and ``target``."""

    def act(y):
        u, _ = controller.act(params, controller.init_carry(params), y, target, jax.random.PRNGKey(0))
        return u

    return jax.jacfwd(act)(obs)


def closed_loop_matrix(gain: jax.Array, env_params: plane.EnvParams) -> jax.Array:
    """The linearized closed loop ``A [6, 6]`` on ``z = [x - g, v, a]`` (module docstring);
    ``gain [2, 4]``; the rotation and action map are those of ``env_params``."""
    dt, kappa = env_params.dt, env_params.kappa
    eye, zero = jnp.eye(2), jnp.zeros((2, 2))
    feedback = kappa * plane.control_map(env_params).T @ gain  # [2, 4]: a' = feedback @ [x - g; v]
    return jnp.block(
        [
            [eye, dt * eye, zero],
            [zero, eye, dt * eye],
            [feedback[:, :2], feedback[:, 2:], zero],
        ]
    )


def spectral_radius(gain: jax.Array, env_params: plane.EnvParams) -> jax.Array:
    """``max |eig(A)|`` of ``closed_loop_matrix``: the loop's per-step contraction ([])."""
    return jnp.max(jnp.abs(jnp.linalg.eigvals(closed_loop_matrix(gain, env_params))))


def radius_over_rotations(gain: jax.Array, env_params: plane.EnvParams, gammas_deg: jax.Array) -> jax.Array:
    """``spectral_radius`` at every rotation of ``gammas_deg [G]`` (one vmap): ``[G]``."""
    return jax.vmap(lambda g: spectral_radius(gain, env_params.replace(rotation_deg=g)))(gammas_deg)


def stability_margin(gain: jax.Array, env_params: plane.EnvParams, step_deg: float = 0.25) -> jax.Array:
    """``[lo, hi]`` in degrees: the first rotation below and above 0 (on a grid of ``step_deg``)
    at which the linearized loop's spectral radius reaches 1, the rotation of ``env_params``
    replaced (its action map kept). ``lo <= 0 <= hi``; ``[0, 0]`` when the loop is unstable
    already at 0; ``±NO_LOSS_DEG`` on a side where it never loses stability."""
    n = int(round(NO_LOSS_DEG / step_deg))
    side = jnp.arange(1, n + 1, dtype=jnp.float32) * step_deg  # [n]: step .. 180
    grid = jnp.concatenate([jnp.zeros((1,)), side, -side])
    unstable = radius_over_rotations(gain, env_params, grid) >= 1.0  # [2n+1]

    def first(mask, angles):
        return jnp.where(mask.any(), angles[jnp.argmax(mask)], NO_LOSS_DEG)

    hi = first(unstable[1 : n + 1], side)
    lo = -first(unstable[n + 1 :], side)
    return jnp.where(unstable[0], jnp.zeros(2), jnp.stack([lo, hi]))


def gain_summary(gain: jax.Array) -> dict[str, jax.Array]:
    """Scalars of ``gain [..., 2, 4]`` comparable with the LQR's ``-K = -[k_x I, k_v I]``:
    ``k_x``, ``k_v`` (minus the mean diagonal of each block: the isotropic part, positive for a
    restoring gain) and ``twist_x_deg``, ``twist_v_deg`` (the angle by which each block's
    conformal part ``-(a + d)/2 - i (c - b)/2`` is rotated away from a pure restoring gain)."""
    out = {}
    for name, block in (("x", gain[..., :, :2]), ("v", gain[..., :, 2:])):
        a, b, c, d = block[..., 0, 0], block[..., 0, 1], block[..., 1, 0], block[..., 1, 1]
        out[f"k_{name}"] = -(a + d) / 2
        out[f"twist_{name}_deg"] = jnp.rad2deg(jnp.arctan2(-(c - b) / 2, -(a + d) / 2))
    return out


def saturation_fraction(actions: jax.Array, u_max: float, level: float = 0.99) -> jax.Array:
    """Share of steps at which some component of ``actions [..., T, 2]`` is at ``|u| >=
    level * u_max``; shape ``[...]``."""
    return jnp.mean(jnp.any(jnp.abs(actions) >= level * u_max, axis=-1), axis=-1)
