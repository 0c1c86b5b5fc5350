"""Every controller implements ``jaxtp.controller.Controller`` (pyright checks the annotated
list below against the protocol) and behaves as it promises: ``act`` returns an action ``[2]``
in the control box and a carry of the same structure as ``init_carry``'s, and a controller is
hashable (it is a jit static argument)."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp.baselines.lqr import LQRController, lqr_gain
from jaxtp.baselines.open_loop import OpenLoopController
from jaxtp.config import preset
from jaxtp.controller import Controller
from jaxtp.evaluate import policy_controller
from jaxtp.train import init_train_state

CFG = preset("tiny")
CONTROLLERS: list[tuple[str, Controller]] = [
    ("lqr", LQRController(u_max=1.0)),
    ("policy", policy_controller(CFG, deterministic=True)),
    ("open_loop", OpenLoopController(u_max=1.0)),
]


def _params(name: str):
    if name == "lqr":
        return LQRController.params(5.0)
    if name == "policy":
        return init_train_state(CFG, jax.random.PRNGKey(0)).policy_params
    return jnp.asarray([[2.0, -0.25], [0.5, 0.5]])  # a plan [T=2, 2]; 2.0 is outside the box


@pytest.mark.parametrize("name, controller", CONTROLLERS, ids=[n for n, _ in CONTROLLERS])
def test_act_returns_a_bounded_action_and_a_carry_like_init_carry(name, controller):
    params = _params(name)
    carry0 = controller.init_carry(params)
    obs, target = jnp.asarray([0.1, -0.2, 0.0, 0.3]), jnp.asarray([0.7, 0.0, 0.0, 0.0])
    u, carry1 = controller.act(params, carry0, obs, target, jax.random.PRNGKey(1))
    chex.assert_shape(u, (2,))
    assert float(jnp.max(jnp.abs(u))) <= 1.0
    assert jax.tree.structure(carry1) == jax.tree.structure(carry0)
    hash(controller)
    if name == "lqr":  # u = clip(-K (y - x_target)) with the appendix's K
        np.testing.assert_allclose(u, np.clip(-lqr_gain() @ np.asarray(obs - target), -1, 1), rtol=1e-5)
    if name == "open_loop":  # the plan's first action, clipped; the carry counts steps
        np.testing.assert_array_equal(u, [1.0, -0.25])
        assert int(carry1) == 1
