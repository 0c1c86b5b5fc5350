"""Online adaptation (issue 13): the general action map of the task, the map estimator on
synthetic transitions, the carry-passing block rollout, the protocol's shapes, and recovery of
an adaptive LQR with an exact model. Learned-agent figures are measured (docs/adaptation/)."""

from __future__ import annotations

from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp import evaluate as ev
from jaxtp.adapt import estimator as es
from jaxtp.adapt.agents import MapAgent
from jaxtp.adapt.models import PhysicsModel
from jaxtp.adapt.planner import PlannerSettings, Residual, rls
from jaxtp.adapt.protocol import Schedule, run_protocol
from jaxtp.baselines.lqr import LQRController
from jaxtp.config import preset
from jaxtp.envs import plane
from jaxtp.validation import ConfigError

ROOT = Path(__file__).resolve().parents[1]
CFG = preset("tiny")


def rot(deg):
    g = np.deg2rad(deg)
    return np.array([[np.cos(g), -np.sin(g)], [np.sin(g), np.cos(g)]])


# ------------------------------------------------------------------------------------------
# The task's action map


def test_action_map_is_applied_after_clip_and_rotation():
    A = np.array([[0.5, 0.3], [-0.2, 1.5]], np.float32)
    p = plane.EnvParams(rotation_deg=30.0, action_map=A)
    u = np.array([2.0, -0.4], np.float32)  # clipped to [1, -0.4] first
    expected = np.array([1.0, -0.4]) @ rot(30.0) @ A
    np.testing.assert_allclose(plane.rotate_control(jnp.asarray(u), p), expected, atol=1e-6)
    np.testing.assert_allclose(plane.control_map(p), rot(30.0) @ A, atol=1e-6)
    maps = jnp.stack([jnp.eye(2), -jnp.eye(2), jnp.asarray(A)])  # vmap over perturbations
    out = jax.vmap(lambda m: plane.rotate_control(jnp.ones(2) * 0.5, p.replace(rotation_deg=0.0, action_map=m)))(maps)
    chex.assert_shape(out, (3, 2))
    np.testing.assert_allclose(out[1], [-0.5, -0.5], atol=1e-7)


@pytest.mark.parametrize(
    "bad, shown",
    [
        (np.zeros((2, 2)), "must be invertible"),
        ([[1.0, 2.0], [2.0, 4.0]], "must be invertible"),
        ([[np.nan, 0.0], [0.0, 1.0]], "must be finite"),
        ([[np.inf, 0.0], [0.0, 1.0]], "must be finite"),
        (np.eye(3), "shape (2, 2)"),
    ],
)
def test_bad_action_map_is_named(bad, shown):
    with pytest.raises(ConfigError, match="EnvParams.action_map") as exc:
        plane.EnvParams(action_map=np.asarray(bad)).validate()
    assert shown in str(exc.value)


# ------------------------------------------------------------------------------------------
# The estimator on synthetic transitions (exact model, random controls, no assumption of a rotation)

MAPS = {
    "rotation 180": -np.eye(2),
    "reflection": np.array([[0.0, 1.0], [1.0, 0.0]]),
    "gain 0.5 + shear": np.array([[0.5, 0.3], [0.0, 0.5]]),
    "rotation 135 x 0.8 + shear": 0.8 * rot(135) @ np.array([[1.0, 0.4], [0.0, 1.0]]),
}


@jax.jit
def _synthetic_errors(M, key):
    """Estimate ``M`` from 100 steps of random controls (with a stabilising term that knows M,
    only to keep the state inside the box): relative error after every step ``[100]``."""
    env = plane.EnvParams(action_map=M)
    model, settings = PhysicsModel(), es.EstimatorSettings()
    Minv = jnp.linalg.inv(M)

    def step(c, xs):
        obs, st, est, win = c
        noise, k = xs
        est = es.update(settings, model, (), est, win, obs)
        u = jnp.clip(noise - (2.0 * obs[:2] + obs[2:]) @ Minv, -1.0, 1.0)
        win = es.push(model, (), win, est.A, obs, u)
        obs, st, _ = plane.step(k, st, u, env)
        return (obs, st, est, win), es.relative_error(est.A, M)

    k_reset, k_u, k_steps = jax.random.split(key, 3)
    st = jax.tree.map(lambda a: a[0], ev.eval_states(False, 1))
    obs, st = plane.reset_to(k_reset, st, env)
    init = (obs, st, es.init_estimate(settings), es.init_window(model, settings))
    xs = (0.5 * jax.random.normal(k_u, (100, 2)), jax.random.split(k_steps, 100))
    return jax.lax.scan(step, init, xs)[1]


@pytest.mark.parametrize("name", list(MAPS))
def test_estimator_recovers_known_maps(name):
    M = jnp.asarray(MAPS[name], jnp.float32)
    err = np.stack([np.asarray(_synthetic_errors(M, jax.random.PRNGKey(s))) for s in range(3)])
    assert np.all(err[:, 0] > 0.3)  # it starts at the identity, far from M
    assert np.all(err[:, 49] < 0.1), err[:, 49]
    assert np.all(err[:, 99] < 0.05), err[:, 99]


def test_safe_inverse_and_box():
    A = jnp.array([[2.0, 0.0], [0.0, 0.5]])
    np.testing.assert_allclose(es.safe_inverse(A, 0.2), np.linalg.inv(np.asarray(A)), rtol=1e-5)
    np.testing.assert_allclose(es.safe_inverse(jnp.array([[1.0, 0.0], [0.0, 0.01]]), 0.2), [[1, 0], [0, 5]], rtol=1e-5)
    np.testing.assert_allclose(es.to_box(jnp.array([3.0, -1.5]), 1.0), [1.0, -0.5])  # direction kept
    np.testing.assert_allclose(es.to_box(jnp.array([0.3, -0.5]), 1.0), [0.3, -0.5])


def test_residual_rls_recovers_a_linear_residual():
    d = 6
    W_true = jax.random.normal(jax.random.PRNGKey(1), (d, 4))
    phis = jax.random.normal(jax.random.PRNGKey(2), (300, d))
    s = PlannerSettings(forgetting=0.999, p0=10.0, max_trace_per_dim=100.0)

    def step(res, phi):
        return rls(res, phi, phi @ W_true - phi @ res.W, s), None

    res, _ = jax.lax.scan(step, Residual(jnp.zeros((d, 4)), s.p0 * jnp.eye(d)), phis)
    np.testing.assert_allclose(res.W, W_true, atol=1e-3)


# ------------------------------------------------------------------------------------------
# Rollouts over blocks and the protocol

SHORT = plane.EnvParams(episode_steps=60)
PARAMS = {"policy": (), "transition": (), "K": LQRController.params(), "map": jnp.eye(2)}


def _protocol(mode, gammas, schedule, seeds=2):
    agent = MapAgent(CFG, "lqr", mode, physics=True)
    perts = jax.vmap(lambda g: SHORT.replace(rotation_deg=g))(jnp.asarray(gammas, jnp.float32))
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    return jax.device_get(run_protocol(keys, agent, PARAMS, SHORT, perts, schedule, False))


SCHED = Schedule(baseline=1, exposure=2, washout=1, reexposure=1, switch_step=15)


@pytest.fixture(scope="module")
def lqr_runs():
    return {m: _protocol(m, [0.0, 180.0, 90.0], SCHED) for m in ("none", "map")}


def test_protocol_shapes(lqr_runs):
    out = lqr_runs["map"]
    P, S, B, T = 3, 2, 5, SHORT.episode_steps
    chex.assert_shape(out.blocks.J, (P, S, B, 8))
    chex.assert_shape(out.blocks.pos, (P, S, B, 8, T + 1, 2))
    chex.assert_shape(out.blocks.map_error, (P, S, B, 8, T))
    chex.assert_shape(out.switch.J, (P, S, 8))
    assert np.all(np.isfinite(out.blocks.J))


def test_block_of_a_plain_controller_equals_the_evaluation(lqr_runs):
    """The carry-passing block rollout plays the 8-target evaluation's episodes exactly."""
    key = jax.random.fold_in(jax.random.split(jax.random.PRNGKey(0), 2)[0], 0)
    ref = ev.evaluate(key, LQRController(), PARAMS["K"], SHORT, False)
    np.testing.assert_allclose(lqr_runs["none"].blocks.J[0, 0, 0], ref.J_per_target, rtol=1e-6)


def test_adaptive_lqr_equals_lqr_at_gamma0_and_recovers_at_180(lqr_runs):
    none, ad = lqr_runs["none"].blocks.J.mean(-1), lqr_runs["map"].blocks.J.mean(-1)  # [P, S, B]
    # gamma = 0: every block within 1 % of the plain LQR (exact model, so A_hat stays ~ I).
    np.testing.assert_allclose(ad[0], none[0], rtol=0.01)
    J0 = none[0, :, 0]
    for p in (1, 2):  # 180 and 90 degrees: the plain LQR fails, the adaptive one recovers
        assert np.all(none[p, :, 1] > 1.8 * J0)
        assert np.all(ad[p, :, 1] < 1.5 * J0), (ad[p, :, 1], J0)
        assert np.all(ad[p, :, 2] < 1.1 * J0)
        assert np.all(ad[p, :, 4] < 1.1 * J0)  # re-exposure
    me = lqr_runs["map"].blocks.map_error[1]  # 180 degrees: [S, B, 8, T]
    assert np.all(me[:, 1, 0, -1] < 0.5 * me[:, 1, 0, 0])  # the first exposure episode excites one direction
    assert np.all(me[:, 2, -1, -1] < 0.05), me[:, 2, -1, -1]  # after two blocks' 8 directions: within 5 %


# ------------------------------------------------------------------------------------------
# scripts/adapt.py: bad input


@pytest.fixture(scope="module")
def adapt_main():
    return load_script(ROOT / "scripts" / "adapt.py").main


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["--action-map", "1,2,2,4"], "--action-map '1,2,2,4' must be invertible"),
        (["--action-map", "nan,0,0,1"], "--action-map must be a finite number"),
        (["--action-map", "1,0,1"], "--action-map must be 4 comma-separated numbers"),
        (["--adapter", "magic"], "unknown adapter 'magic'"),
        (["--gamma", "inf"], "--gamma must be a finite number"),
        (["--seeds", "0"], "--seeds must be a positive integer"),
    ],
)
def test_adapt_script_bad_input(adapt_main, capsys, tmp_path, argv, shown):
    assert_exits_2_with_one_line(adapt_main, ["--run", str(tmp_path)] + argv, capsys, shown)


def test_adapt_script_missing_run(adapt_main, capsys, tmp_path):
    assert_exits_2_with_one_line(adapt_main, ["--run", str(tmp_path / "nope")], capsys, "does not exist")
    assert_exits_2_with_one_line(adapt_main, ["--run", str(tmp_path)], capsys, "is not a training run")


def test_evaluate_lqr_action_map_flag(capsys):
    """``--action-map -1,0,0,-1`` is the 180 degree rotation; a singular map exits 2 naming it."""
    import json

    from jaxtp.cli.common import run_main

    main = load_script(ROOT / "scripts" / "evaluate_lqr.py").main
    payloads = []
    for argv in (["--action-map", "-1,0,0,-1", "--json"], ["--gamma", "180", "--json"]):
        with pytest.raises(SystemExit) as exc:
            run_main(main, argv)
        assert exc.value.code == 0
        payloads.append(json.loads(capsys.readouterr().out))
    assert payloads[0]["action_map"] == [[-1.0, 0.0], [0.0, -1.0]] and "action_map" not in payloads[1]
    np.testing.assert_allclose(
        payloads[0]["stationary"]["J_per_target"], payloads[1]["stationary"]["J_per_target"], rtol=1e-4
    )
    assert_exits_2_with_one_line(main, ["--action-map", "1,1,1,1"], capsys, "--action-map '1,1,1,1' must be invertible")
