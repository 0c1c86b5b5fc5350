"""scripts/evaluate.py: a saved run's policy on the 8-target task beside the LQR, and the
shared pieces in jaxtp.cli.eval. Mostly in-process (``main``); one subprocess checks the exit
status end to end."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp.baselines.lqr import PAPER_K
from jaxtp.cli import eval as eval_cli
from jaxtp.cli.common import run_main
from jaxtp.config import preset
from jaxtp.run import checkpoint as ckpt
from jaxtp.run.files import save_config
from jaxtp.run.reader import load_run
from jaxtp.run.runner import run_training
from jaxtp.train import init_train_state

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "evaluate.py"
E2E_CFG = preset("tiny", iterations=3)  # the runner tests' config: one compile per session
GAMMAS_ARG = "-90,-60,0,60,90"  # the conftest sweep


def _load(name, path):
    mod = load_script(path)
    return mod


@pytest.fixture(scope="module")
def script():
    return _load("evaluate_script", SCRIPT)


@pytest.fixture(scope="module")
def lqr_script():
    return _load("evaluate_lqr_script_for_eval", ROOT / "scripts" / "evaluate_lqr.py")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    run = tmp_path_factory.mktemp("tiny_run")
    run_training(E2E_CFG, run)
    return run


@pytest.fixture(scope="module")
def two_seed_run(tmp_path_factory, run_dir):
    """A 2-seed run directory without training: seed 0 is the trained tiny run, seed 1 a fresh
    (untrained) state."""
    run = tmp_path_factory.mktemp("two_seeds")
    trained = load_run(run_dir).state
    fresh = init_train_state(E2E_CFG, jax.random.PRNGKey(E2E_CFG.seed + 1))
    fresh = fresh.replace(iteration=trained.iteration)
    state = jax.tree.map(lambda a, b: jnp.stack([a, b]), trained, fresh)
    save_config(run, E2E_CFG, 2)
    ckpt.save(run / "checkpoints", int(trained.iteration), state, [], info={"config": E2E_CFG.to_dict(), "seeds": 2})
    return run


def _json_run(script, capsys, *argv) -> dict:
    assert script.main(list(argv)) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # exactly one JSON object
    return json.loads(out)


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def _assert_eval_json(d):
    assert set(d) >= {"stationary", "moving"}
    for cond in ("stationary", "moving"):
        assert set(d[cond]) == {"J", "J_per_target"}
        assert len(d[cond]["J_per_target"]) == 8
        np.testing.assert_allclose(d[cond]["J"], np.mean(d[cond]["J_per_target"]), rtol=1e-5)


# ------------------------------------------------------------------------------------------
# JSON shape and numbers


def test_json_shape_with_sweep(script, capsys, run_dir):
    p = _json_run(script, capsys, "--run", str(run_dir), "--json", "--gammas", GAMMAS_ARG)
    assert set(p) == {
        "run",
        "seed_index",
        "iteration",
        "gamma",
        "noise",
        "seed",
        "stationary",
        "moving",
        "sweep",
        "lqr",
    }
    assert p["run"] == str(run_dir) and p["seed_index"] == 0 and p["iteration"] == E2E_CFG.iterations
    assert p["gamma"] == 0.0 and p["noise"] is True and p["seed"] is None
    _assert_eval_json(p)
    assert set(p["lqr"]) == {"K", "stationary", "moving", "sweep"}
    _assert_eval_json(p["lqr"])
    np.testing.assert_allclose(p["lqr"]["K"], PAPER_K, atol=1e-6)
    for sweep in (p["sweep"], p["lqr"]["sweep"]):
        assert [r["gamma"] for r in sweep] == [-90.0, -60.0, 0.0, 60.0, 90.0]
        assert all(set(r) == {"gamma", "stationary", "moving"} for r in sweep)
    # gamma 0 of the sweep is the main evaluation (same key, same episodes)
    at0 = {r["gamma"]: r for r in p["sweep"]}[0.0]
    np.testing.assert_allclose(at0["stationary"], p["stationary"]["J"], rtol=1e-5)
    lqr0 = {r["gamma"]: r for r in p["lqr"]["sweep"]}
    assert lqr0[90.0]["stationary"] > lqr0[60.0]["stationary"] > lqr0[0.0]["stationary"]


def test_default_key_reproduces_the_runs_own_metrics(script, capsys, run_dir):
    """Without --seed the episodes are the run's evaluation episodes: J equals metrics.csv's last
    row, and the LQR's J equals final.json's."""
    p = _json_run(script, capsys, "--run", str(run_dir), "--json")
    assert "sweep" not in p and "sweep" not in p["lqr"]
    last = load_run(run_dir).metric_rows(0)[-1]
    final = json.loads((run_dir / "final.json").read_text())
    np.testing.assert_allclose(p["stationary"]["J"], last["J_stationary"], rtol=1e-5)
    np.testing.assert_allclose(p["moving"]["J"], last["J_moving"], rtol=1e-5)
    np.testing.assert_allclose(p["lqr"]["stationary"]["J"], final["lqr_J_stationary"], rtol=1e-5)
    np.testing.assert_allclose(p["lqr"]["moving"]["J"], final["lqr_J_moving"], rtol=1e-5)
    assert p["stationary"]["J"] != p["lqr"]["stationary"]["J"]


def test_seed_gamma_and_no_noise_match_evaluate_lqr(script, lqr_script, capsys, run_dir):
    args = ["--json", "--no-noise", "--gamma=-60", "--seed", "3"]
    p = _json_run(script, capsys, "--run", str(run_dir), *args)
    assert p["gamma"] == -60.0 and p["noise"] is False and p["seed"] == 3
    ref = _json_run(lqr_script, capsys, *args)
    for cond in ("stationary", "moving"):
        np.testing.assert_allclose(p["lqr"][cond]["J_per_target"], ref[cond]["J_per_target"], rtol=1e-6)
    np.testing.assert_allclose(p["lqr"]["K"], ref["K"])
    # another key and rotation: other numbers than the default evaluation
    default = _json_run(script, capsys, "--run", str(run_dir), "--json")
    assert p["stationary"]["J"] != default["stationary"]["J"]


@pytest.mark.slow  # restoring a 2-seed run compiles the vmapped init (~6 s)
def test_seed_index_picks_the_seed(script, capsys, run_dir, two_seed_run):
    single = _json_run(script, capsys, "--run", str(run_dir), "--json", "--seed", "1")
    s0 = _json_run(script, capsys, "--run", str(two_seed_run), "--json", "--seed", "1", "--seed-index", "0")
    s1 = _json_run(script, capsys, "--run", str(two_seed_run), "--json", "--seed", "1", "--seed-index", "1")
    assert s0["seed_index"] == 0 and s1["seed_index"] == 1
    np.testing.assert_allclose(s0["stationary"]["J_per_target"], single["stationary"]["J_per_target"], rtol=1e-6)
    assert s1["stationary"]["J"] != s0["stationary"]["J"]  # the other seed's policy
    np.testing.assert_allclose(s1["lqr"]["stationary"]["J"], s0["lqr"]["stationary"]["J"], rtol=1e-6)


# ------------------------------------------------------------------------------------------
# Table and files


def test_table_and_out_files(script, capsys, run_dir, tmp_path):
    out = tmp_path / "eval"
    assert script.main(["--run", str(run_dir), "--gammas", GAMMAS_ARG, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert str(run_dir) in text and "noise = on" in text
    for head in ("policy stationary", "policy moving", "LQR stationary", "LQR moving", "mean", "gamma"):
        assert head in text
    names = {p.name for p in out.iterdir()}
    assert names == {"eval.csv", "lqr_eval.csv", "sweep.csv", "lqr_sweep.csv", "trajectories.png", "sweep.png"}
    rows = _read_csv(out / "eval.csv")
    assert rows[0] == ["condition", "target", "angle_deg", "J"] and len(rows) == 17
    lqr_rows = _read_csv(out / "lqr_eval.csv")
    assert [r[3] for r in rows[1:]] != [r[3] for r in lqr_rows[1:]]
    mean_stat = np.mean([float(r[3]) for r in rows[1:9]])
    assert f"{mean_stat:.6f}" in text
    assert [float(r[0]) for r in _read_csv(out / "sweep.csv")[1:]] == [-90.0, -60.0, 0.0, 60.0, 90.0]
    for png in ("trajectories.png", "sweep.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"wrote {out / 'sweep.png'}" in text


# ------------------------------------------------------------------------------------------
# Bad input


@pytest.mark.parametrize(
    "make, shown",
    [
        (lambda tmp, run: tmp / "no_such_run", "no_such_run"),
        (lambda tmp, run: tmp, None),  # an existing directory without a run: named in the message
        (lambda tmp, run: tmp / "file.txt", "file.txt"),
    ],
)
def test_a_directory_without_a_run_exits_2_naming_it(script, capsys, tmp_path, run_dir, make, shown):
    path = make(tmp_path, run_dir)
    if path.name == "file.txt":
        path.write_text("x")
    with pytest.raises(SystemExit) as exc:
        run_main(script.main, ["--run", str(path), "--json"])
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert str(path) in lines[0] and (shown is None or shown in lines[0])


def test_a_run_without_checkpoints_exits_2(script, capsys, tmp_path):
    save_config(tmp_path, E2E_CFG, 1)
    with pytest.raises(SystemExit) as exc:
        run_main(script.main, ["--run", str(tmp_path)])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and str(tmp_path) in lines[0] and "checkpoint" in lines[0]


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["--gamma", "nan"], "nan"),
        (["--gammas", "1,abc"], "abc"),
        (["--seed", "-1"], "seed"),
        (["--seed-index", "-1"], "-1"),
        (["--seed-index", "1"], "seed-index 1"),  # a single-seed run
        (["--sweep", "--gammas", "0,1"], "--gammas"),
        (["--bogus"], "--bogus"),
    ],
)
def test_bad_input_exits_2_with_one_line(script, capsys, run_dir, argv, shown):
    assert_exits_2_with_one_line(script.main, ["--run", str(run_dir), *argv], capsys, shown)


def test_run_is_required(script, capsys):
    with pytest.raises(SystemExit) as exc:
        run_main(script.main, ["--json"])
    assert exc.value.code == 2
    assert "--run" in capsys.readouterr().err


def test_subprocess_missing_run_dir_exit_2_without_traceback(tmp_path):
    missing = tmp_path / "nothing_here"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--run", str(missing), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(missing) in lines[0] and "Traceback" not in proc.stderr


# ------------------------------------------------------------------------------------------
# jaxtp.cli.eval


def test_join_negative_values():
    assert eval_cli.join_negative_values(["--gammas", "-90,0", "--gamma", "-5", "--run", "-x"]) == [
        "--gammas=-90,0",
        "--gamma=-5",
        "--run",
        "-x",
    ]
    assert eval_cli.join_negative_values(["--gamma", "--json"]) == ["--gamma", "--json"]


def test_sweep_gammas_match_the_library():
    from jaxtp.evaluate import sweep_gammas

    opts = eval_cli.EvalOptions(0.0, None, True, True, 0, None, False)
    np.testing.assert_array_equal(opts.sweep_gammas(), np.asarray(sweep_gammas(15.0)))
    gammas = opts.sweep_gammas()
    assert gammas is not None and gammas.dtype == np.float32 and len(gammas) == 25
    assert eval_cli.EvalOptions(0.0, None, False, True, 0, None, False).sweep_gammas() is None
