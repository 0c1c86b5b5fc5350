"""The visuomotor-adaptation protocol: a baseline block at gamma = 0, exposure blocks under the
perturbation, washout blocks without it (the adapter keeps running: aftereffects), re-exposure
blocks (savings), and a separate case that switches the perturbation on mid-episode.

A block is the 8-target task played in sequence; the agent's carry (its adapter state) runs on
across episodes and blocks. ``run_protocol`` is one compiled program per agent, vmapped over
perturbations ``[P]`` and seeds ``[S]``; every agent plays the same episodes (same keys).
"""

from __future__ import annotations

import dataclasses
import functools

import chex
import jax
import jax.numpy as jnp
from flax import struct

from jaxtp.adapt.rollout import EpisodeOut, block, switch_case
from jaxtp.envs import plane
from jaxtp.validation import ConfigError

PHASES = ("baseline", "exposure", "washout", "reexposure")


@dataclasses.dataclass(frozen=True)
class Schedule:
    baseline: int = 1
    exposure: int = 5
    washout: int = 2
    reexposure: int = 2
    switch_step: int = 20  # the mid-episode case switches the perturbation on after this many steps

    def validate(self, episode_steps: int) -> "Schedule":
        for name in ("baseline", "exposure"):
            if getattr(self, name) < 1:
                raise ConfigError(
                    f"--{name if name != 'exposure' else 'blocks'} must be at least 1, got {getattr(self, name)}"
                )
        for name in ("washout", "reexposure"):
            if getattr(self, name) < 0:
                raise ConfigError(f"--{name} must be non-negative, got {getattr(self, name)}")
        if not 0 <= self.switch_step < episode_steps:
            raise ConfigError(f"--switch-step must be in [0, {episode_steps}), got {self.switch_step}")
        return self

    @property
    def phases(self) -> tuple[str, ...]:
        """The phase of every block, in order (``[n_blocks]``)."""
        return sum(((p,) * getattr(self, p) for p in PHASES), ())

    @property
    def perturbed(self) -> tuple[bool, ...]:
        return tuple(p in ("exposure", "reexposure") for p in self.phases)


class ProtocolOut(struct.PyTreeNode):
    """One agent's protocol; leading axes ``[P, S]`` when vmapped."""

    blocks: EpisodeOut  # J [B, 8], pos [B, 8, T+1, 2], map_error [B, 8, T]
    switch: EpisodeOut  # J [8], pos [8, T+1, 2], map_error [8, T]


def protocol(key, params, env0: plane.EnvParams, env_pert: plane.EnvParams, *, controller, schedule: Schedule):
    """The whole schedule for one seed and one perturbation (``env_pert``; ``env0`` has none).
    The switch case starts from the carry after the baseline block(s)."""
    flags = jnp.asarray(schedule.perturbed)
    carry = controller.init_carry(params)

    def one_block(cc, xs):
        b, flag = xs
        env = jax.tree.map(lambda a, c: jnp.where(flag, c, a), env0, env_pert)
        out, cc = block(jax.random.fold_in(key, b), controller, params, env, cc)
        return cc, out

    nb = schedule.baseline
    carry, base = jax.lax.scan(one_block, carry, (jnp.arange(nb), flags[:nb]))
    _, rest = jax.lax.scan(one_block, carry, (jnp.arange(nb, len(flags)), flags[nb:]))
    blocks = jax.tree.map(lambda a, b: jnp.concatenate([a, b], 0), base, rest)
    switch = switch_case(
        jax.random.fold_in(key, 10_000), controller, params, env0, env_pert, schedule.switch_step, carry
    )
    return ProtocolOut(blocks=blocks, switch=switch)


@functools.partial(jax.jit, static_argnames=("controller", "schedule", "seed_axis"))
def run_protocol(
    keys: chex.PRNGKey,
    controller,
    params,
    env0: plane.EnvParams,
    env_perts: plane.EnvParams,
    schedule: Schedule,
    seed_axis: bool,
) -> ProtocolOut:
    """``keys [S]``, ``env_perts`` with leading ``[P]`` -> ``ProtocolOut`` with ``[P, S]``.
    ``seed_axis``: whether the policy/transition params carry the leading ``[S]`` axis (a
    multi-seed run) or are shared (one trained seed; the seeds are then evaluation noise)."""
    p_axes = {k: (0 if seed_axis and k in ("policy", "transition") else None) for k in params}
    fn = functools.partial(protocol, controller=controller, schedule=schedule)
    per_seed = jax.vmap(fn, in_axes=(0, p_axes, None, None))
    return jax.vmap(per_seed, in_axes=(None, None, None, 0))(keys, params, env0, env_perts)
