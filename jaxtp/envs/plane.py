"""The 2-D point-mass reaching task of the paper's appendix "Task Description", gymnax-style.

State: position, velocity and a hidden acceleration (each ``[2]``), the target's circular
motion and the step counter. Observation: ``y = [x1, x2, v1, v2] + xi * N(0, 1)``, shape ``[4]``.
Target vector: ``[p1, p2, w1, w2]`` (position and true velocity), shape ``[4]``.

One step, with the *old* values on the right-hand side (so a control reaches the position
three steps later)::

    x   <- clip(x + dt * v     + zeta_x * n, -x_max, x_max)
    v   <- clip(v + dt * a     + zeta_v * n, -v_max, v_max)
    a   <- clip(kappa * u'     + zeta_a * n, -a_max, a_max)
    u'   = clip(u, -u_max, u_max) @ [[cos g, -sin g], [sin g, cos g]] @ A

``A = EnvParams.action_map`` is a general ``[2, 2]`` map (identity by default: the paper's task).

Everything is pure and jittable; ``vmap`` works over keys, states and params (a gamma sweep
is a ``vmap`` over ``EnvParams.rotation_deg``, a perturbation sweep one over ``action_map``).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxtp.envs import targets as tg
from jaxtp.validation import check_params_concrete


class EnvParams(struct.PyTreeNode):
    """Every constant of the appendix, defaults from the paper's Table 3.

    All fields but ``episode_steps`` are pytree leaves, so they may be traced or vmapped.
    ``rotation_deg`` is the control rotation gamma in **degrees**; ``action_map`` ``[2, 2]`` a
    further linear map applied after it (``u' = clip(u) @ R(gamma) @ action_map``), identity by
    default; it must be finite with ``|det| >= validation.MIN_MAP_DET``.
    """

    dt: float = 0.02
    kappa: float = 5.0
    u_max: float = 1.0
    x_max: float = 1.0
    v_max: float = 1.0
    zeta_x: float = 0.001  # process-noise std of position
    zeta_v: float = 0.001  # process-noise std of velocity
    zeta_a: float = 0.001  # process-noise std of acceleration
    xi_x: float = 0.001  # observation-noise std of position
    xi_v: float = 0.001  # observation-noise std of velocity
    rotation_deg: float = 0.0
    # Training distribution of start states and targets (see jaxtp.envs.targets.sample_target).
    start_range: float = 0.8
    target_range: float = 0.8
    moving_fraction: float = 0.0
    max_target_speed: float = 0.5
    action_map: chex.Array = struct.field(default_factory=lambda: np.eye(2, dtype=np.float32))
    episode_steps: int = struct.field(pytree_node=False, default=200)

    @property
    def a_max(self):
        """Acceleration bound, ``kappa * u_max`` (DEVELOPERS.md)."""
        return self.kappa * self.u_max

    def noise_free(self) -> "EnvParams":
        """The same task with every process and observation noise set to zero."""
        return self.replace(zeta_x=0.0, zeta_v=0.0, zeta_a=0.0, xi_x=0.0, xi_v=0.0)

    def validate(self) -> "EnvParams":
        """Raise ``ValueError`` naming the first bad field; returns ``self`` for chaining."""
        check_params_concrete(self)
        return self


class EnvState(struct.PyTreeNode):
    """Full (partly hidden) state of one episode. Shapes for a single episode."""

    pos: jax.Array  # [2]
    vel: jax.Array  # [2]
    acc: jax.Array  # [2] hidden from the observation
    target: tg.TargetMotion
    time: jax.Array  # [] int32, steps taken so far


def rotation_matrix(rotation_deg) -> jax.Array:
    """``[[cos g, -sin g], [sin g, cos g]]`` for gamma in degrees; shape ``[2, 2]``."""
    g = jnp.deg2rad(jnp.asarray(rotation_deg, jnp.float32))
    c, s = jnp.cos(g), jnp.sin(g)
    return jnp.array([[c, -s], [s, c]])


def control_map(params: EnvParams) -> jax.Array:
    """The whole linear map from clipped control to ``u'``: ``R(gamma) @ action_map``, ``[2, 2]``."""
    return rotation_matrix(params.rotation_deg) @ jnp.asarray(params.action_map, jnp.float32)


def rotate_control(u: jax.Array, params: EnvParams) -> jax.Array:
    """Clip ``u [..., 2]`` to ``±u_max``, rotate and map it: ``u' = u @ R(gamma) @ A`` (appendix
    eq., with the general action map ``A``)."""
    u = jnp.clip(u, -params.u_max, params.u_max)
    return u @ rotation_matrix(params.rotation_deg) @ jnp.asarray(params.action_map, jnp.float32)


def observe(key: chex.PRNGKey, state: EnvState, params: EnvParams) -> jax.Array:
    """Noisy observation ``[x1, x2, v1, v2]``, shape ``[4]``."""
    std = jnp.concatenate([jnp.full((2,), params.xi_x), jnp.full((2,), params.xi_v)])
    clean = jnp.concatenate([state.pos, state.vel])
    return clean + std * jax.random.normal(key, (4,), clean.dtype)


def target_vector(state: EnvState, params: EnvParams) -> jax.Array:
    """The target ``[p1, p2, w1, w2]`` at the state's current step, shape ``[4]``."""
    return tg.target_at(state.target, state.time, params.dt)


def init_state(pos, target: tg.TargetMotion, vel=None, acc=None) -> EnvState:
    """A state at step 0 from a position ``[2]`` (velocity and acceleration default to 0)."""
    pos = jnp.asarray(pos, jnp.float32)
    chex.assert_shape(pos, (2,))
    zeros = jnp.zeros((2,), jnp.float32)
    vel = zeros if vel is None else jnp.asarray(vel, jnp.float32)
    acc = zeros if acc is None else jnp.asarray(acc, jnp.float32)
    return EnvState(pos=pos, vel=vel, acc=acc, target=target, time=jnp.zeros((), jnp.int32))


def reset(key: chex.PRNGKey, params: EnvParams) -> tuple[jax.Array, EnvState]:
    """Random training episode: start uniform in ``±start_range``, zero velocity/acceleration,
    a target from ``targets.sample_target``. Returns ``(obs [4], state)``."""
    k_pos, k_target, k_obs = jax.random.split(key, 3)
    pos = jax.random.uniform(k_pos, (2,), minval=-1.0, maxval=1.0) * params.start_range
    state = init_state(pos, tg.sample_target(k_target, params))
    return observe(k_obs, state, params), state


def reset_to(key: chex.PRNGKey, state: EnvState, params: EnvParams) -> tuple[jax.Array, EnvState]:
    """Start from a given state (evaluation); returns ``(obs [4], state)``."""
    return observe(key, state, params), state


def step(
    key: chex.PRNGKey, state: EnvState, action: jax.Array, params: EnvParams
) -> tuple[jax.Array, EnvState, jax.Array]:
    """Advance one step of ``dt``.

    Args:
      action: ``[2]`` control ``u`` (clipped to ``±u_max`` here).
    Returns:
      ``(obs [4], next_state, distance [])`` where ``distance`` is the Euclidean distance
      between the true next position and the target at the next step (the summand of J).
    """
    action = jnp.asarray(action)
    if action.shape != (2,):
        raise ValueError(f"action must have shape (2,), got {action.shape}")
    if not jnp.issubdtype(action.dtype, jnp.floating):
        raise ValueError(f"action must be a float array, got dtype {action.dtype}")
    k_x, k_v, k_a, k_obs = jax.random.split(key, 4)

    def noise(k, std):
        return std * jax.random.normal(k, (2,), jnp.float32)

    pos = jnp.clip(state.pos + params.dt * state.vel + noise(k_x, params.zeta_x), -params.x_max, params.x_max)
    vel = jnp.clip(state.vel + params.dt * state.acc + noise(k_v, params.zeta_v), -params.v_max, params.v_max)
    acc = params.kappa * rotate_control(action.astype(jnp.float32), params) + noise(k_a, params.zeta_a)
    acc = jnp.clip(acc, -params.a_max, params.a_max)
    nxt = state.replace(pos=pos, vel=vel, acc=acc, time=state.time + 1)
    distance = jnp.linalg.norm(pos - target_vector(nxt, params)[:2])
    return observe(k_obs, nxt, params), nxt, distance
