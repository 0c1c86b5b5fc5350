"""The one interface every controller offers to rollouts: a ``typing.Protocol``.

A controller is a small, hashable, static object (so it can be a ``jit`` static argument and
each kind compiles once); its numbers travel separately as a pytree ``params``:

    carry = controller.init_carry(params)                     # one episode's memory (() if none)
    action, carry = controller.act(params, carry, obs, target, key)
        # obs [4] = [x1, x2, v1, v2], target [4] = [p1, p2, w1, w2], action [2]

Implemented by ``jaxtp.baselines.lqr.LQRController`` (params ``K [2, 4]``),
``jaxtp.models.policy.PolicyController`` (the policy's Flax params) and
``jaxtp.baselines.open_loop.OpenLoopController`` (a plan ``[T, 2]``); ``jaxtp.rollout``,
``jaxtp.evaluate`` and ``jaxtp.cli.eval`` take any ``Controller`` (pyright checks the fit).
"""

from __future__ import annotations

from typing import Any, Protocol

import chex
import jax


class Controller(Protocol):
    def init_carry(self, params: Any) -> Any: ...

    def act(
        self, params: Any, carry: Any, obs: jax.Array, target: jax.Array, key: chex.PRNGKey
    ) -> tuple[jax.Array, Any]: ...
