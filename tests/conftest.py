"""Shared fixtures: paper parameters, the LQR and a few evaluation results computed once."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import pytest

from jaxtp import evaluate as ev
from jaxtp.baselines.lqr import LQRController
from jaxtp.envs import plane
from jaxtp.rollout import rollout

# Compiled functions shared by several test modules (each jit object compiles separately, and
# compiling is most of the test time on a small machine).
ROLLOUT = jax.jit(rollout, static_argnums=1)  # (key, controller, ctrl_params, env_params, state)
VRESET = jax.jit(jax.vmap(plane.reset, in_axes=(0, None)))  # (keys [N], params)


@dataclasses.dataclass(frozen=True)
class OpenLoop:
    """A test controller playing a fixed action sequence ``params [T, 2]`` (carry = step)."""

    def init_carry(self, params: Any) -> Any:
        return jnp.zeros((), jnp.int32)

    def act(self, params: Any, carry: Any, obs: jax.Array, target: jax.Array, key: jax.Array) -> tuple[jax.Array, Any]:
        return params[carry], carry + 1


@pytest.fixture(scope="session")
def open_loop() -> OpenLoop:
    return OpenLoop()


@pytest.fixture(scope="session")
def jit_rollout():
    return ROLLOUT


@pytest.fixture(scope="session")
def vreset():
    return VRESET


@pytest.fixture(scope="session")
def params() -> plane.EnvParams:
    return plane.EnvParams()


@pytest.fixture(scope="session")
def nf_params() -> plane.EnvParams:
    """The paper's task with every noise switched off."""
    return plane.EnvParams().noise_free()


@pytest.fixture(scope="session")
def lqr():
    """``(controller, K [2, 4] float32)``."""
    return LQRController(), LQRController.params()


@pytest.fixture(scope="session")
def lqr_eval_nf(lqr, nf_params):
    """Noise-free LQR evaluation at gamma = 0, key 0: ``{"stationary", "moving"}``."""
    controller, K = lqr
    return jax.device_get(ev.evaluate_both(jax.random.PRNGKey(0), controller, K, nf_params))


@pytest.fixture(scope="session")
def lqr_eval_noisy(lqr, params):
    """LQR evaluation with the paper's noise at gamma = 0, key 0."""
    controller, K = lqr
    return jax.device_get(ev.evaluate_both(jax.random.PRNGKey(0), controller, K, params))


SWEEP_GAMMAS = (-90.0, -60.0, 0.0, 60.0, 90.0)


@pytest.fixture(scope="session")
def lqr_sweep_nf(lqr, nf_params):
    """Noise-free LQR ``gamma_sweep`` over ``SWEEP_GAMMAS``: ``(gammas [5], {"stationary": [5, 8],
    "moving": [5, 8]})``."""
    controller, K = lqr
    gammas = jnp.asarray(SWEEP_GAMMAS, jnp.float32)
    return gammas, jax.device_get(ev.gamma_sweep(jax.random.PRNGKey(0), controller, K, nf_params, gammas))


def load_script(path):
    """Import a script under ``scripts/`` as a module (its ``main`` can run in-process)."""
    path = Path(path)
    spec = importlib.util.spec_from_file_location(f"script_{path.stem}", path)
    assert spec is not None and spec.loader is not None, path
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def assert_exits_2_with_one_line(main, argv, capsys, shown: str = "") -> str:
    """``run_main(main, argv)`` exits 2, prints nothing on stdout and one line on stderr that
    contains ``shown`` and no traceback; returns that line."""
    from jaxtp.cli.common import run_main

    with pytest.raises(SystemExit) as exc:
        run_main(main, argv)
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in lines[0]
    assert shown in lines[0]
    return lines[0]
