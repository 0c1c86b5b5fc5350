"""rejax baselines: the deterministic controller is rejax's own policy without its noise, the
evaluation is the paper's (same keys as the paper's agent), SAC learns at a small budget, and
scripts/baselines_rl.py refuses bad input with one line."""

import dataclasses
import json
from pathlib import Path
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("rejax")

import rejax
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp.baselines import rl_policy, rl_sac, rl_train
from jaxtp.config import preset
from jaxtp.evaluate import (
    evaluate_both,
    evaluation_key,
)
from jaxtp.train import initial_state

ROOT = Path(__file__).resolve().parents[1]
SMALL: dict[str, Any] = dict(num_envs=4, fill_buffer=64, batch_size=32, num_epochs=1)  # cheap to build, not to learn
PPO_SMALL: dict[str, Any] = dict(num_envs=4, num_steps=8, num_minibatches=2)


@dataclasses.dataclass(frozen=True)
class RandomController:
    """Uniform random actions in the control box (the baseline a learner must beat)."""

    def init_carry(self, params):
        return ()

    def act(self, params, carry, obs, target, key):
        return jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0), carry


def _quiet_actor(name, ts):
    """The train state with the policy's std forced to e^-10, so rejax's samples are its mean."""
    p = jax.tree.map(lambda x: x, ts.actor_ts.params)
    if name == "sac":
        layer = p["params"]["action_log_std"]
        layer["kernel"] = jnp.zeros_like(layer["kernel"])
        layer["bias"] = jnp.full_like(layer["bias"], -10.0)
    else:
        p["params"]["action_log_std"] = jnp.full_like(p["params"]["action_log_std"], -10.0)
    return ts.replace(actor_ts=ts.actor_ts.replace(params=p))


@pytest.mark.parametrize("name", ["sac", "ppo"])
def test_controller_acts_like_rejax_policy_without_noise(name):
    algo = rl_train.make_algo(name, 1024, **(SMALL if name == "sac" else PPO_SMALL))
    ts = algo.init_state(jax.random.PRNGKey(0))
    # observation statistics away from (0, 1), so a missing normalization would show
    ts = ts.replace(
        obs_rms_state=ts.obs_rms_state.replace(mean=jnp.linspace(-0.3, 0.3, 8), var=jnp.linspace(0.2, 2.0, 8))
    )
    ts = _quiet_actor(name, ts)
    ctrl, params = rl_policy.controller(algo), rl_policy.controller_params(algo, ts)
    act = algo.make_act(ts)
    for k in range(5):
        x = jax.random.uniform(jax.random.PRNGKey(k), (8,), minval=-1.0, maxval=1.0)
        u, _ = ctrl.act(params, (), x[:4], x[4:], jax.random.PRNGKey(99))
        np.testing.assert_allclose(u, act(x, jax.random.PRNGKey(k)), atol=1e-3)
        assert np.all(np.abs(u) <= 1.0)


def test_eval_key_is_the_paper_agents_evaluation_key():
    agent = initial_state(preset("tiny", seed=5), 0)  # the state scripts/train.py --seed 5 starts from
    np.testing.assert_array_equal(rl_train.eval_key(5), evaluation_key(agent))
    assert not np.array_equal(rl_train.eval_key(5), rl_train.eval_key(6))


def test_task_config_is_the_published_one_with_the_task_overrides():
    assert rl_train.config_of("sac", "published") == rl_train.CONFIGS["sac"]
    task = rl_train.config_of("sac")
    overridden = rl_train.TASK_OVERRIDES["sac"]
    assert {k: v for k, v in task.items() if k not in overridden} == {
        k: v for k, v in rl_train.CONFIGS["sac"].items() if k not in overridden
    }
    assert task["gamma"] == 0.99 and task["reward_scale"] == 100.0 and task["num_epochs"] == 8
    assert rl_train.config_of("ppo") == rl_train.CONFIGS["ppo"]
    assert rl_train.config_of("sac", gamma=0.9)["gamma"] == 0.9  # overrides come last
    algo = rl_train.make_algo("sac", 300_000)
    assert isinstance(algo, rl_sac.SAC) and algo.gamma == pytest.approx(0.99) and algo.num_epochs == 8
    assert float(algo.env_params.reward_scale) == 100.0
    assert float(rl_train.make_algo("sac", 300_000, config="published").env_params.reward_scale) == 1.0
    # a run's buffer holds at most its transitions; the recorded config is the one the algorithm got
    small = rl_train.make_algo("sac", 50_000)
    assert isinstance(small, rl_sac.SAC)
    assert rl_train.run_config("sac", 50_000)["buffer_size"] == small.buffer_size == 50_000
    assert rl_train.run_config("sac", 3_000_000)["buffer_size"] == rl_train.CONFIGS["sac"]["buffer_size"]
    with pytest.raises(ValueError, match="unknown sac setting 'nosuch'"):
        rl_train.config_of("sac", nosuch=1)
    with pytest.raises(ValueError, match="unknown config 'tuned'"):
        rl_train.config_of("sac", "tuned")


def test_uniform_replay_buffer_samples_only_filled_entries():
    algo = rl_train.make_algo("sac", 1024, **SMALL)
    buf = algo.init_state(jax.random.PRNGKey(0)).replay_buffer
    assert isinstance(buf, rl_sac.UniformReplayBuffer)
    # 5 transitions whose reward is their index, in a buffer of 1024 entries
    batch = jax.tree.map(lambda a: jnp.zeros((5, *a.shape[1:]), a.dtype), buf.data)
    buf = buf.extend(batch._replace(reward=jnp.arange(5.0)))
    drawn = buf.sample(4000, jax.random.PRNGKey(1)).reward
    chex.assert_shape(drawn, (4000,))
    counts = np.bincount(np.asarray(drawn, np.int64), minlength=5)
    assert counts.size == 5 and np.all(counts > 700)  # uniform over the 5 filled ones (800 expected)
    chex.assert_shape(buf.sample(16, jax.random.PRNGKey(2)).obs, (16, 8))


def test_make_algo_configures_rejax_and_checks_input():
    algo = rl_train.make_algo("ppo", 300_000)
    assert isinstance(algo, rejax.PPO) and algo.gamma == pytest.approx(0.95) and algo.normalize_observations
    assert algo.eval_freq % (algo.num_envs * algo.num_steps) == 0
    assert algo.env_params.env.moving_fraction == 0.0 and algo.obs_space.shape == (8,)
    with pytest.raises(ValueError, match="unknown algorithm 'dqn'"):
        rl_train.make_algo("dqn", 100)
    with pytest.raises(ValueError, match="steps must be a positive integer"):
        rl_train.make_algo("sac", 0)
    with pytest.raises(ValueError, match="unknown training targets"):
        rl_train.train("sac", 100, 1, variants=("mixed",))


# SAC with the task config (rl_train.TASK_OVERRIDES) at half the paper's experience: measured
# (docs/rl-baselines/sac-300k) J ~ 1.0-1.6 from 110 k steps on, against 3.9 for random actions.
SAC_TEST_STEPS = 150_000


@pytest.mark.slow
def test_small_sac_beats_the_random_policy():
    res = rl_train.train("sac", SAC_TEST_STEPS, 2, variants=("stationary",), points=10)
    assert res["curve_J_stationary"].shape == (1, 2, res["curve_step"].size)
    np.testing.assert_array_equal(res["J_stationary"], res["curve_J_stationary"][0, :, -1])
    random_J = np.mean(
        [
            float(
                evaluate_both(rl_train.eval_key(s), RandomController(), (), rl_train.eval_env_params())["stationary"].J
            )
            for s in range(2)
        ]
    )
    late = res["curve_J_stationary"][0, :, -(res["curve_step"].size // 3) :].mean()
    # learning threshold (ours): the last third of the curve, both seeds, at most 0.5 x random
    assert late < 0.5 * random_J, (late, random_J, res["curve_J_stationary"].round(2))


@pytest.fixture(scope="module")
def rl_main():
    return load_script(ROOT / "scripts" / "baselines_rl.py").main


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["--algo", "dqn", "--steps", "10"], "--algo must be one of sac, ppo, got 'dqn'"),
        (["--algo", "sac", "--steps", "0"], "--steps must be positive, got 0"),
        (["--algo", "ppo", "--steps", "10", "--seeds", "0"], "--seeds must be positive, got 0"),
        (["--algo", "ppo"], "--steps"),
        (["--algo", "sac", "--steps", "10", "--config", "x"], "--config must be one of task, published, got 'x'"),
        (["--algo", "sac", "--steps", "10", "--set", "gamma"], "--set must be KEY=VALUE, got 'gamma'"),
        (["--algo", "sac", "--steps", "10", "--set", "nosuch=1"], "unknown sac setting 'nosuch'"),
    ],
)
def test_bad_input_exits_2(rl_main, capsys, argv, shown):
    assert_exits_2_with_one_line(rl_main, argv, capsys, shown)


def test_missing_extra_names_it(rl_main, capsys, monkeypatch):
    import builtins
    import sys

    import jaxtp.baselines

    real_import = builtins.__import__

    def blocked(name, globals=None, locals=None, fromlist=(), level=0):
        if name == "rejax" or name.startswith("rejax."):
            raise ImportError(f"No module named {name!r}", name="rejax")
        return real_import(name, globals, locals, fromlist, level)

    monkeypatch.setattr(builtins, "__import__", blocked)
    monkeypatch.delitem(sys.modules, "jaxtp.baselines.rl_train")
    monkeypatch.delattr(jaxtp.baselines, "rl_train")
    line = assert_exits_2_with_one_line(rl_main, ["--algo", "sac", "--steps", "10"], capsys, "pip install -e .[rl]")
    assert "rejax is missing" in line


@pytest.mark.slow
def test_script_prints_exactly_the_promised_json_and_writes_the_curve(tmp_path, capsys):
    from jaxtp.cli.common import run_main

    script = load_script(ROOT / "scripts" / "baselines_rl.py")
    with pytest.raises(SystemExit) as exc:
        run_main(
            script.main,
            [
                "--algo",
                "ppo",
                "--steps",
                "4096",
                "--seeds",
                "2",
                "--out",
                str(tmp_path),
                "--json",
                "--set",
                "gamma=0.9",
            ],
        )
    assert exc.value.code == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["algo", "steps", "seeds", "J_stationary", "J_moving", "wall_s"]
    assert out["algo"] == "ppo" and out["seeds"] == 2 and out["steps"] >= 4096
    assert len(out["J_stationary"]) == len(out["J_moving"]) == 2 and all(np.isfinite(out["J_moving"]))
    rows = (tmp_path / "curve.csv").read_text().splitlines()
    assert rows[0] == "algo,train_targets,seed,step,J_stationary,J_moving"
    assert len(rows) == 1 + 2 * 2 * 2  # header + variants x seeds x (before training, after 1 evaluation)
    last = [r.split(",") for r in rows[1:] if r.split(",")[3] == str(out["steps"])]
    st = [float(r[4]) for r in last if r[1] == "stationary"]
    assert st == pytest.approx(out["J_stationary"])
    # config.json: the full config used, the --set override included
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["name"] == "task" and config["gamma"] == 0.9
    assert {k: v for k, v in config.items() if k not in ("name", "gamma")} == {
        k: v for k, v in rl_train.CONFIGS["ppo"].items() if k != "gamma"
    }
