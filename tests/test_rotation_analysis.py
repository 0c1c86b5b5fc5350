"""scripts/rotation_analysis.py and jaxtp.report.rotation_analysis on a 2-seed run: each seed's
figures agree with the evaluation and the stability module computed independently; the LQR's
row is its known gain and margin; bad input exits 2."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp import evaluate as ev
from jaxtp import stability as st
from jaxtp.config import preset
from jaxtp.envs import plane
from jaxtp.run import checkpoint as ckpt
from jaxtp.run.files import save_config
from jaxtp.train import init_train_state

ROOT = Path(__file__).resolve().parents[1]
CFG = preset("tiny", iterations=3)
GAMMAS = "-60,-30,0,30,60"


@pytest.fixture(scope="module")
def script():
    return load_script(ROOT / "scripts" / "rotation_analysis.py")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """Two untrained seeds saved as a run (the analysis reads any policy)."""
    run = tmp_path_factory.mktemp("rot_run")
    states = [init_train_state(CFG, jax.random.PRNGKey(CFG.seed + i)) for i in range(2)]
    state = jax.tree.map(lambda a, b: jnp.stack([a, b]), *states)
    save_config(run, CFG, 2)
    ckpt.save(run / "checkpoints", 0, state, [], info={"config": CFG.to_dict(), "seeds": 2})
    return run, states


@pytest.fixture(scope="module")
def result(script, run_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("rot_out")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert (
            script.main(
                ["--run", str(run_dir[0]), "--label", "untrained", "--gammas", GAMMAS, "--out", str(out), "--json"]
            )
            == 0
        )
    assert buf.getvalue().count("\n") == 1
    return json.loads(buf.getvalue()), out


def test_each_seed_matches_the_evaluation_and_the_stability_module(result, run_dir):
    payload, _ = result
    (entry,) = payload["runs"]
    assert entry["label"] == "untrained" and entry["seeds"] == [0, 1]
    assert payload["gammas"] == [-60.0, -30.0, 0.0, 30.0, 60.0]
    env = CFG.env_params()
    ctrl = ev.policy_controller(CFG, deterministic=True)
    for state, seed in zip(run_dir[1], entry["per_seed"]):
        J0 = ev.evaluate(ev.evaluation_key(state), ctrl, state.policy_params, env, False).J
        np.testing.assert_allclose(seed["J0"], float(J0), rtol=1e-5)
        assert len(seed["J_gamma"]) == 5
        targets = jax.vmap(plane.target_vector, in_axes=(0, None))(ev.eval_states(False), env)
        gains = jax.vmap(lambda y: st.controller_gain(ctrl, state.policy_params, y, y))(targets)
        np.testing.assert_allclose(seed["margin_targets"], st.stability_margin(gains.mean(0), env), atol=1e-6)
        np.testing.assert_allclose(
            seed["k_x_targets"], float(st.gain_summary(gains)["k_x"].mean()), rtol=1e-4, atol=1e-6
        )
        assert set(seed["saturation"]) == {"-60", "-30", "0", "30", "60"}
        assert all(0.0 <= v <= 1.0 for v in seed["saturation"].values())


def test_the_lqr_row_has_its_gain_and_margin(result):
    lqr = result[0]["runs"][0]["lqr"]
    np.testing.assert_allclose([lqr["k_x_targets"], lqr["k_v_targets"]], [3.1623, 1.5050], rtol=1e-4)
    np.testing.assert_allclose(lqr["margin_targets"], [-61.25, 61.25], atol=0.5)
    assert lqr["action_at_targets"] == pytest.approx(0.0, abs=1e-6)


def test_out_writes_the_table_the_csv_and_the_figure(result):
    payload, out = result
    assert json.loads((out / "rotation.json").read_text()) == payload
    with (out / "rotation.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["model"] for r in rows] == ["untrained", "untrained", "LQR"]
    table = (out / "rotation.md").read_text().splitlines()
    assert len(table) == 4 and table[-1].startswith("| LQR |")
    assert (out / "rotation.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "argv,shown",
    [
        (["--gammas", "-30,30"], "include 0"),
        (["--label", "a", "--label", "b"], "one --label per --run"),
        (["--gammas", "0,0,30"], "distinct"),
        (["--label", " "], "--label must be"),
        (["--iteration", "7"], "no checkpoint of iteration 7 (kept: [0])"),
        (["--iteration", "-1"], "--iteration"),
        (["--iteration", "0", "--iteration", "0"], "once per --run"),
    ],
)
def test_bad_input_exits_2_with_one_line(script, run_dir, capsys, argv, shown):
    assert_exits_2_with_one_line(script.main, ["--run", str(run_dir[0])] + argv, capsys, shown)


def test_a_missing_run_exits_2(script, tmp_path, capsys):
    assert_exits_2_with_one_line(script.main, ["--run", str(tmp_path / "nope")], capsys, "nope")


def test_iteration_picks_that_checkpoint_and_a_one_seed_run_gets_a_seed_axis(tmp_path):
    from jaxtp.report import rotation_analysis as ra

    old, new = (init_train_state(CFG, jax.random.PRNGKey(k)) for k in (3, 4))
    save_config(tmp_path, CFG, 1)
    for it, state in ((1, old), (2, new)):
        ckpt.save(tmp_path / "checkpoints", it, state, [], info={"config": CFG.to_dict(), "seeds": 1})
    env, ctrl = CFG.env_params(), ev.policy_controller(CFG, deterministic=True)
    for it, state in ((1, old), (None, new)):
        r = ra.analyze_run(tmp_path, [0.0, 30.0], iteration=it)
        assert r["iteration"] == (it or 2) and r["seeds"] == [CFG.seed]
        J0 = ev.evaluate(ev.evaluation_key(state), ctrl, state.policy_params, env, False).J
        np.testing.assert_allclose(r["per_seed"][0]["J0"], float(J0), rtol=1e-5)


def test_one_iteration_per_run_analyses_each_in_turn(script, tmp_path, capsys):
    save_config(tmp_path, CFG, 1)
    for it, k in ((1, 3), (2, 4)):
        state = init_train_state(CFG, jax.random.PRNGKey(k))
        ckpt.save(tmp_path / "checkpoints", it, state, [], info={"config": CFG.to_dict(), "seeds": 1})
    argv = ["--run", str(tmp_path), "--iteration", "2", "--run", str(tmp_path), "--iteration", "1"]
    assert script.main(argv + ["--gammas", "0,45", "--json"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert [r["iteration"] for r in runs] == [2, 1] and [r["label"] for r in runs] == [tmp_path.name] * 2
