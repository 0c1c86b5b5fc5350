"""Algorithm 1's pieces (jaxtp.train) and the runner around them (jaxtp.run.runner): which model an
update touches, one whole iteration, policy_delay, the scanned ``make_train``, resume and
multi-seed runs reproducing single uninterrupted runs. (Learning itself: tests/test_learning.py.)"""

from __future__ import annotations

import csv
import dataclasses
import json

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp import memory as mem
from jaxtp.config import preset
from jaxtp.run.runner import run_training
from jaxtp.train import (
    init_train_state,
    jit_iteration,
    make_train,
    play_episodes,
    update_policy,
    update_transition,
)

CFG = preset("tiny")
# The runner tests share this config with tests/test_checkpoint.py and tests/test_bad_input.py,
# so a whole pytest session compiles its iteration once.
E2E_CFG = preset("tiny", iterations=3)

PLAY = jax.jit(play_episodes, static_argnums=0)
UPDATE_T = jax.jit(update_transition, static_argnums=0)
UPDATE_P = jax.jit(update_policy, static_argnums=0)


def leaves_equal(a, b) -> bool:
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def leaves_changed(a, b) -> list[bool]:
    return [not np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b))]


@pytest.fixture(scope="module")
def filled():
    """A fresh state whose memory holds one batch of E played episodes, and those episodes."""
    st = init_train_state(CFG, jax.random.PRNGKey(0))
    eps = PLAY(CFG, st.policy_params, jax.random.PRNGKey(1))
    return st.replace(memory=mem.add(st.memory, eps)), eps


# ------------------------------------------------------------------------------------------
# Playing and updating


def test_play_episodes_shapes_and_bounds(filled):
    st, eps = filled
    E, T = CFG.episodes_per_iteration, CFG.episode_steps
    chex.assert_shape(eps.obs, (E, T + 1, 4))
    chex.assert_shape(eps.target, (E, T + 1, 4))
    chex.assert_shape(eps.action, (E, T, 2))
    chex.assert_tree_all_finite(eps)
    assert float(jnp.abs(eps.action).max()) <= CFG.u_max
    assert float(jnp.std(eps.action)) > 0.3  # the stochastic policy explores
    assert not np.allclose(eps.obs[0, 0], eps.obs[1, 0])  # episodes start in different places
    assert int(st.memory.size) == E and int(st.memory.ptr) == E


def test_update_policy_changes_pi_only(filled):
    st, _ = filled
    new, m = UPDATE_P(CFG, st, jax.random.PRNGKey(2))
    assert all(leaves_changed(st.policy_params, new.policy_params))  # every leaf of pi moved
    assert leaves_equal(st.transition_params, new.transition_params)  # upsilon untouched
    assert leaves_equal(st.transition_opt, new.transition_opt)
    assert leaves_equal(st.memory, new.memory) and int(new.iteration) == int(st.iteration)
    assert set(m) == {"policy_loss", "policy_grad_norm"}
    assert np.isfinite(float(m["policy_loss"])) and float(m["policy_grad_norm"]) > 0


def test_update_transition_changes_upsilon_only(filled):
    st, _ = filled
    new, m = UPDATE_T(CFG, st, jax.random.PRNGKey(3))
    assert all(leaves_changed(st.transition_params, new.transition_params))
    assert leaves_equal(st.policy_params, new.policy_params)  # pi untouched
    assert leaves_equal(st.policy_opt, new.policy_opt)
    assert set(m) == {"transition_loss", "transition_train_mse", "transition_grad_norm"}
    assert all(np.isfinite(float(v)) for v in m.values())


# ------------------------------------------------------------------------------------------
# Whole iterations


def test_iteration_advances_everything_and_reports_metrics():
    step = jit_iteration(E2E_CFG, 0)  # the runner's cache key: (cfg, 0)
    st0 = init_train_state(E2E_CFG, jax.random.PRNGKey(0))
    p0 = jax.device_get(st0.policy_params)
    st1, m1 = step(st0)  # st0 is donated
    st2, m2 = step(st1)
    assert int(st2.iteration) == 2
    assert int(st2.memory.size) == 2 * E2E_CFG.episodes_per_iteration
    assert not leaves_equal(p0, st2.policy_params)
    expected = {
        "transition_loss",
        "transition_train_mse",
        "transition_grad_norm",
        "policy_loss",
        "policy_grad_norm",
        "J_stationary",
        "J_moving",
        "pred_mse_1step",
        "pred_mse_ar",
        "transition_notfinite_count",
        "transition_total_notfinite",
        "policy_notfinite_count",
        "policy_total_notfinite",
    }
    assert set(m2) == expected
    for m in (m1, m2):
        chex.assert_tree_all_finite(m)
        assert 0 < float(m["J_stationary"]) < 10 and 0 < float(m["J_moving"]) < 10
        assert float(m["transition_total_notfinite"]) == 0
    assert float(m2["transition_loss"]) < float(m1["transition_loss"])


@pytest.mark.slow
def test_policy_delay_freezes_pi_then_releases_it():
    cfg = dataclasses.replace(CFG, iterations=3, policy_delay=2)
    _, metrics = jax.jit(make_train(cfg))(jax.random.PRNGKey(0))
    loss = np.asarray(metrics["policy_loss"])
    assert np.isnan(loss[:2]).all() and np.isfinite(loss[2])
    J = np.asarray(metrics["J_stationary"])
    assert J[0] == J[1] != J[2]  # the same deterministic policy (and episodes) until pi learns
    assert np.all(np.diff(np.asarray(metrics["transition_loss"])) != 0)  # upsilon learns throughout


@pytest.mark.slow
def test_make_train_scan_equals_the_iteration_loop():
    """PureJaxRL's ``train(key)`` (a scan over iterations) and the runner's jitted step."""
    cfg = E2E_CFG
    state, metrics = jax.jit(make_train(cfg))(jax.random.PRNGKey(0))
    step = jit_iteration(cfg, 0)
    st = init_train_state(cfg, jax.random.PRNGKey(0))
    for i in range(cfg.iterations):
        st, m = step(st)
        for k, v in m.items():
            np.testing.assert_allclose(float(v), float(metrics[k][i]), rtol=1e-4, atol=1e-7, err_msg=k)
    assert int(state.iteration) == cfg.iterations


# ------------------------------------------------------------------------------------------
# The runner: resume and seeds


def read_rows(run_dir) -> list[dict]:
    with open(run_dir / "metrics.csv", newline="") as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    run = tmp_path_factory.mktemp("uninterrupted")
    calls = []
    final = run_training(E2E_CFG, run, progress_fn=lambda it, metrics: calls.append((it, metrics)))
    return run, final, calls


def test_progress_fn_gets_each_iteration_and_its_metrics_row(uninterrupted):
    run, _, calls = uninterrupted
    assert [it for it, _ in calls] == [1, 2, 3]
    assert [m for _, m in calls] == read_rows(run)  # the rows of metrics.csv, as written


def test_run_writes_the_promised_files(uninterrupted):
    run, final, _ = uninterrupted
    assert set(final) == {"iterations", "J_stationary", "J_moving", "lqr_J_stationary", "lqr_J_moving", "wall_s"}
    assert final["iterations"] == E2E_CFG.iterations
    assert json.loads((run / "final.json").read_text()) == final
    saved = json.loads((run / "config.json").read_text())
    assert saved["seeds"] == 1 and saved["config"]["iterations"] == E2E_CFG.iterations
    rows = read_rows(run)
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    assert rows[-1]["J_stationary"] == final["J_stationary"]
    assert 0.3 < final["lqr_J_stationary"] < 0.45  # the LQR on the same episodes
    assert (run / "checkpoints").is_dir() and any((run / "checkpoints").iterdir())


def test_resume_after_stopping_gives_the_uninterrupted_metrics(uninterrupted, tmp_path):
    run, final, _ = uninterrupted
    part = tmp_path / "resumed"
    stopped = run_training(E2E_CFG, part, stop_after=1)
    assert stopped["iterations"] == 1 and len(read_rows(part)) == 1
    resumed = run_training(E2E_CFG, part, resume=True)
    assert without_wall(read_rows(part)) == without_wall(read_rows(run))  # exactly
    assert {k: v for k, v in resumed.items() if k != "wall_s"} == {k: v for k, v in final.items() if k != "wall_s"}


@pytest.mark.slow
def test_two_seeds_equal_two_single_seed_runs(uninterrupted, tmp_path):
    run0, _, _ = uninterrupted
    final2 = run_training(E2E_CFG, tmp_path / "two", n_seeds=2)
    run_training(dataclasses.replace(E2E_CFG, seed=1), tmp_path / "one")
    rows2 = without_wall(read_rows(tmp_path / "two"))
    assert sorted({r["seed"] for r in rows2}) == [0.0, 1.0] and len(rows2) == 2 * E2E_CFG.iterations
    singles = {0: without_wall(read_rows(run0)), 1: without_wall(read_rows(tmp_path / "one"))}
    for seed, rows1 in singles.items():
        mine = [r for r in rows2 if r["seed"] == seed]
        assert [r["iteration"] for r in mine] == [r["iteration"] for r in rows1]
        for a, b in zip(mine, rows1):
            assert set(a) == set(b)
            for k in a:
                np.testing.assert_allclose(a[k], b[k], rtol=1e-5, atol=1e-8, err_msg=f"seed {seed} {k}")
    assert len(final2["per_seed"]) == 2
    assert final2["J_stationary"] == pytest.approx(np.mean([s["J_stationary"] for s in final2["per_seed"]]))
    # the seeds really differ
    assert singles[0][-1]["J_stationary"] != singles[1][-1]["J_stationary"]
