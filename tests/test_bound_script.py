"""scripts/bound.py: the JSON object's shape and consistency, the table, one-line errors; and the
receding-horizon reference (jaxtp.baselines.receding_horizon) against hand cases and the bound."""

from __future__ import annotations

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp.baselines import optimum
from jaxtp.baselines import receding_horizon as rh
from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.evaluate import eval_states

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bound.py"
FAST = ["--steps", "30", "--rh-iters", "3", "--refine-steps", "0"]


@pytest.fixture(scope="module")
def script():
    return load_script(SCRIPT)


def test_json_is_one_object_with_the_documented_shape(script, capsys):
    assert script.main(["--gamma", "-45", "--json", *FAST]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    payload = json.loads(out)
    assert payload["gamma"] == -45.0 and payload["steps"] == 30
    for cond in ("stationary", "moving"):
        c = payload[cond]
        assert np.asarray(c["per_target"]).shape == (8, 2)
        lb, ach = np.asarray(c["per_target"]).T
        assert np.all(lb <= ach + 1e-6) and np.all(lb >= 0)
        assert c["lower_bound"] == pytest.approx(lb.mean()) and c["achieved"] == pytest.approx(ach.mean())
        assert c["checks"]["realizable"] == 8
        assert set(payload["receding_horizon"]) == {"stationary", "moving"}
        # the planner's noise-free episode is an open-loop action sequence too: never below the bound
        assert payload["receding_horizon"][cond] >= c["lower_bound"] - 1e-6
    assert payload["receding_horizon_noisy"]["seed"] == 0


def test_table_says_where_the_optimum_lies(script, capsys):
    assert script.main(["--gamma", "90", *FAST]) == 0
    out = capsys.readouterr().out
    assert out.count("the optimum lies between") == 2 and "receding horizon" in out


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["--gamma", "abc"], "abc"),
        (["--gamma", "nan"], "nan"),
        (["--gamma", "inf"], "inf"),
        (["--gamma", "1e39"], "1e39"),
        (["--rh-iters", "0"], "--rh-iters"),
        (["--refine-steps", "-1"], "-1"),
        (["--seed", "-1"], "--seed"),
    ],
)
def test_bad_input_exits_2_with_one_line(script, capsys, argv, shown):
    assert_exits_2_with_one_line(script.main, argv, capsys, shown)


def _one(motion_pos, start, gamma, T):
    motion = tg.stationary(jnp.asarray([motion_pos], jnp.float32))
    z = jnp.zeros((1, 2), jnp.float32)
    states = plane.EnvState(
        pos=jnp.asarray([start], jnp.float32), vel=z, acc=z, target=motion, time=jnp.zeros((1,), jnp.int32)
    )
    return plane.EnvParams(rotation_deg=gamma, episode_steps=T), states


def test_receding_horizon_stays_at_a_target_at_the_start():
    env, states = _one([0.3, 0.2], [0.3, 0.2], 30.0, 40)
    assert rh.receding_horizon_J(env, states, n_iter=5) == pytest.approx([0.0], abs=1e-9)


def test_receding_horizon_is_above_the_certified_bound():
    env, states = _one([0.25, -0.1], [0.0, 0.0], 135.0, 40)
    J = rh.receding_horizon_J(env, states, n_iter=30)
    bound = optimum.solve_states(env, states, refine_steps=0).lower_bound
    assert J[0] >= bound[0] - 1e-6
    assert J[0] < 1.2 * bound[0]  # and it does reach the target (far from the J of standing still)


def test_receding_horizon_undoes_a_rotation_the_lqr_cannot(nf_params, lqr_eval_nf):
    """With the true model at gamma = 90 the planner beats the LQR's noise-free J at gamma = 0."""
    J = rh.receding_horizon_J(nf_params.replace(rotation_deg=90.0), eval_states(False), n_iter=30)
    assert J.shape == (8,)
    assert J.mean() < float(lqr_eval_nf["stationary"].J)


def test_receding_horizon_refuses_bad_settings(nf_params):
    for kw in ({"horizon": 0}, {"n_iter": 0}, {"horizon": True}):
        with pytest.raises(ValueError):
            rh.receding_horizon_J(nf_params, eval_states(False), **kw)  # pyright: ignore[reportArgumentType]
