"""scripts/reproduce.py end to end with the tiny preset (2 seeds per regime): every file of the
report, figures that decode with the expected size and are not blank, finite numbers for every
claim with per-seed values and their spread, numbers that agree with every seed's run, ``--from``
without training, and one-line errors with exit status 2.

The tiny reproduction runs ONCE per test session (module fixture, a temporary directory, the
real script in a subprocess); ``--from`` reuses it. Both share a temporary JAX compilation
cache so the second run does not compile everything again."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import chex
import numpy as np
import pytest
from conftest import load_script
from PIL import Image

from jaxtp.report import canvas
from jaxtp.report import claims as cl
from jaxtp.report.claims_spread import FAILS, HOLDS, MIXED, VERDICTS

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "reproduce.py"
ITERATIONS = 3  # tiny preset, shortened further for the test
N_SEEDS = 2  # seeds per regime (vmapped in one program)
FIGURES = (
    "eval_task",
    "learning_curves",
    "predictions",
    "predictions_moving",
    "trajectories",
    "gamma_sweep",
    "lqr_states",
)
CSVS = ("eval_task", "learning_curves", "predictions", "trajectories", "gamma_sweep", "lqr_states", "reaching")
CLAIM_IDS = {
    "approaches_lqr_stationary",
    "approaches_lqr_moving",
    "stationary_lower_mse",
    "stationary_better_J",
    "predictions_diverge",
    "fail_beyond_90",
    "track_lqr",
    "lqr_overshoot",
}
MIN_VARIANCE = 100.0  # grey-level variance of a PNG; a blank (single-colour) canvas has 0


def _run(args, env, timeout=900):
    t0 = time.time()
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout
    )
    return proc, time.time() - t0


@pytest.fixture(scope="module")
def jax_env(tmp_path_factory):
    env = dict(os.environ)
    env.update(
        JAX_COMPILATION_CACHE_DIR=str(tmp_path_factory.mktemp("jax-cache")),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
    )
    return env


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory, jax_env):
    """``(out, proc, seconds)`` of one tiny reproduction."""
    out = tmp_path_factory.mktemp("reproduce") / "tiny"
    proc, seconds = _run(
        [
            "--preset",
            "tiny",
            "--out",
            str(out),
            "--no-progress",
            "--override",
            f"iterations={ITERATIONS}",
            "--seeds",
            str(N_SEEDS),
            "--rh-iters",
            "5",
        ],
        jax_env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc, seconds


@pytest.fixture(scope="module")
def results(reproduced):
    return json.loads((reproduced[0] / "results.json").read_text())


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@pytest.mark.slow
def test_every_file_is_written_and_the_location_printed(reproduced):
    out, proc, _ = reproduced
    for name in ("report.md", "results.json"):
        assert (out / name).is_file() and (out / name).stat().st_size > 500, name
    for name in FIGURES:
        assert (out / "figures" / f"{name}.png").is_file(), name
    assert (out / "figures" / "reaching.gif").is_file()
    for name in CSVS:
        rows = _read_csv(out / "data" / f"{name}.csv")
        assert len(rows) > 5, name
    for regime in ("stationary", "moving"):
        run = out / "runs" / regime
        assert json.loads((run / "config.json").read_text())["config"]["targets"] == regime
        assert len(_read_csv(run / "metrics.csv")) == ITERATIONS * N_SEEDS
        assert (run / "snapshots" / "ckpt_000001" / "manifest.json").is_file()  # the early state
    assert proc.stdout.strip().splitlines()[-1].startswith(f"report written to {out / 'report.md'}")


@pytest.mark.slow
@pytest.mark.parametrize("name", FIGURES)
def test_png_decodes_with_the_expected_size_and_is_not_blank(reproduced, name):
    path = reproduced[0] / "figures" / f"{name}.png"
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.size == canvas.pixel_size(name)
        grey = np.asarray(im.convert("L"), np.float64)
    assert grey.var() > MIN_VARIANCE, (name, grey.var())
    assert np.unique(grey).size > 20


@pytest.mark.slow
def test_gif_is_animated(reproduced):
    with Image.open(reproduced[0] / "figures" / "reaching.gif") as im:
        assert im.format == "GIF" and im.n_frames > 10
        im.seek(0)
        first = np.asarray(im.convert("L"), np.float64)
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("L"), np.float64)
    assert first.var() > MIN_VARIANCE
    assert np.abs(first - last).mean() > 0.1  # the agents moved


@pytest.mark.slow
def test_results_json_has_finite_numbers_for_every_claim(results):
    claims = results["claims"]
    assert {c["id"] for c in claims} == CLAIM_IDS
    assert results["seeds"] == list(range(N_SEEDS))
    for c in claims:
        assert c["claim"] and c["paper"] and isinstance(c["holds"], bool)
        assert c["verdict"] in VERDICTS and c["holds"] == (c["verdict"] == HOLDS)
        assert c["seeds"] == results["seeds"] and c["measured"], c["id"]
        for name, v in c["measured"].items():
            assert all(_finite(v[k]) for k in ("mean", "min", "max")), (c["id"], name, v)
            assert len(v["per_seed"]) in (1, N_SEEDS) and all(_finite(x) for x in v["per_seed"])
            assert v["min"] <= v["mean"] <= v["max"]
            assert v["mean"] == pytest.approx(np.mean(v["per_seed"]))
    policy_claim = {c["id"]: c for c in claims}["approaches_lqr_stationary"]["measured"]
    assert len(policy_claim["J_policy"]["per_seed"]) == N_SEEDS and len(policy_claim["J_LQR"]["per_seed"]) == 1
    for cond in ("stationary", "moving"):
        assert _finite(results["optimum"]["gamma0"]["lower_bound"][cond])
        assert results["optimum"]["gamma0"]["lower_bound"][cond] <= results["optimum"]["gamma0"]["achieved"][cond]
        assert _finite(results["receding_horizon"]["with_noise"][cond][0])
        assert _finite(results["lqr"]["gamma0"][cond]["J"])
    assert _finite(results["overshoot_pct"])
    assert all(_finite(v) for v in results["wall_times_s"].values())
    assert results["config"]["runs"]["stationary"]["iterations"] == ITERATIONS
    assert len(results["gamma_sweep"]["gammas_deg"]) == 25  # -180 .. 180 in 15 degree steps
    for regime in ("stationary", "moving"):
        pol = results["policy"][f"trained_on_{regime}"]
        chex.assert_shape(np.asarray(pol["final"]["moving"]["J_per_target"]), (N_SEEDS, 8))
        chex.assert_shape(np.asarray(pol["pred_mse"]["final"]["ar"]["per_seed"]), (N_SEEDS,))
        sweep = results["gamma_sweep"][f"trained_on_{regime}"][regime]
        chex.assert_shape(np.asarray(sweep["per_seed"]), (N_SEEDS, 25))
        chex.assert_shape(np.asarray(sweep["mean"]), (25,))
        assert np.all(np.asarray(sweep["min"]) <= np.asarray(sweep["max"]))


@pytest.mark.slow
def test_numbers_agree_with_the_runs_and_the_verdicts_with_the_numbers(reproduced, results):
    out = reproduced[0]
    for regime in ("stationary", "moving"):
        rows = _read_csv(out / "runs" / regime / "metrics.csv")
        last = {int(r["seed"]): r for r in rows if int(r["iteration"]) == ITERATIONS}  # every seed's last row
        assert sorted(last) == results["seeds"]
        pol = results["policy"][f"trained_on_{regime}"]
        assert (pol["early_iteration"], pol["final_iteration"]) == (1, ITERATIONS)
        for cond in ("stationary", "moving"):
            per_seed = [float(last[s][f"J_{cond}"]) for s in results["seeds"]]
            assert pol["final"][cond]["J"]["per_seed"] == pytest.approx(per_seed, rel=1e-5)
            assert pol["final"][cond]["J"]["mean"] == pytest.approx(np.mean(per_seed), rel=1e-5)
            assert results["optimum"]["gamma0"]["achieved"][cond] < results["lqr"]["gamma0"][cond]["J"]
        ar = [float(last[s]["pred_mse_ar"]) for s in results["seeds"]]
        assert pol["pred_mse"]["final"]["ar"]["per_seed"] == pytest.approx(ar, rel=1e-4)
    by_id = {c["id"]: c for c in results["claims"]}
    for cond in ("stationary", "moving"):
        m = by_id[f"approaches_lqr_{cond}"]["measured"]
        ratios = np.asarray(m["J_policy"]["per_seed"]) / m["J_LQR"]["mean"]
        assert m["ratio_policy_to_LQR"]["per_seed"] == pytest.approx(ratios.tolist())
        met = ratios <= cl.APPROACH_RATIO
        verdict = HOLDS if met.all() else (FAILS if not met.any() else MIXED)
        assert by_id[f"approaches_lqr_{cond}"]["verdict"] == verdict
    Js = by_id["stationary_better_J"]["measured"]
    pairs = np.asarray(Js["J_stationary_model_on_stationary"]["per_seed"]) / Js["J_moving_model_on_moving"]["per_seed"]
    assert Js["ratio_stationary_to_moving"]["per_seed"] == pytest.approx(pairs.tolist())  # seed i with seed i
    o = by_id["lqr_overshoot"]
    assert o["holds"] == (o["measured"]["overshoot_pct"]["mean"] <= cl.OVERSHOOT_PCT)
    assert o["measured"]["overshoot_pct"]["per_seed"] == [results["lqr_state_evolution"]["overshoot_pct"]]


@pytest.mark.slow
def test_report_md_shows_figures_claims_config_and_wall_times(reproduced, results):
    out = reproduced[0]
    text = (out / "report.md").read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    adaptation = {f"figures/adaptation_{n}.png" for n in ("curves", "gamma", "trajectories", "map_error")}
    extra = {"figures/reaching.gif", "figures/rl_baselines.png", "figures/rotation_analysis.png"}
    assert set(images) == {f"figures/{n}.png" for n in FIGURES} | extra | adaptation
    assert all((out / p).is_file() for p in images)
    for i, c in enumerate(results["claims"], 1):
        assert f"{i}. *{c['claim']}* — {c['verdict']}." in text
        assert f"| **{c['verdict']}** |" in text
    assert re.search(r"J_policy = [-0-9.e]+ \[[-0-9.e]+–[-0-9.e]+\]", text)  # mean [min–max] over the seeds
    assert f"over {N_SEEDS} seeds per training regime" in text
    lc = _read_csv(out / "data" / "learning_curves.csv")
    assert {(r["regime"], int(r["seed"])) for r in lc} == {(g, s) for g in ("stationary", "moving") for s in (0, 1)}
    gamma = _read_csv(out / "data" / "gamma_sweep.csv")
    assert {r["seed"] for r in gamma if r["controller"] == "model trained on moving targets"} == {"0", "1"}
    assert any(r["controller"].startswith("open-loop optimum ≥") for r in gamma)  # the optimum's lines
    for heading in (
        "## Claims",
        "## Wall times",
        "## Configuration",
        "### Where we differ and why",
        "## Beyond the paper: online adaptation",
        "## Why the learned models are less robust to rotation",
    ):
        assert heading in text
    assert f"| iterations ⚠ | {ITERATIONS} | {ITERATIONS} | 150 |" in text


@pytest.mark.slow
def test_rotation_section_analyses_every_seed_of_both_runs(reproduced, results):
    out = reproduced[0]
    rot = results["rotation_analysis"]
    assert rot["labels"] == ["trained on stationary targets", "trained on moving targets"]
    for run, regime in zip(rot["runs"], ("stationary", "moving")):
        assert run["seeds"] == list(range(N_SEEDS)) and len(run["per_seed"]) == N_SEEDS
        # J(0) of the analysis is the report's J of that model on stationary targets, seed by seed.
        per_seed = results["policy"][f"trained_on_{regime}"]["final"]["stationary"]["J"]["per_seed"]
        np.testing.assert_allclose([s["J0"] for s in run["per_seed"]], per_seed, rtol=1e-5)
        assert run["lqr"]["margin_targets"] == pytest.approx([-61.25, 61.25], abs=0.5)
    rows = _read_csv(out / "data" / "rotation_analysis.csv")
    assert len(rows) == 2 * N_SEEDS + 1 and rows[-1]["model"] == "LQR"


@pytest.mark.slow
def test_rl_section_trains_tiny_sac_and_ppo_and_reports_them(reproduced, results):
    out = reproduced[0]
    text = (out / "report.md").read_text()
    assert "## Beyond the paper: model-free RL at the same experience" in text
    rl = results["rl_baselines"]
    curves = {(r["regime"], r["curve"]) for r in rl["summary"] if r["budget"] == "end"}
    assert curves == {(g, c) for g in ("stationary", "moving") for c in ("sac", "ppo", "paper's agent")}
    assert all(_finite(r["J_mean"]) and r["J_min"] <= r["J_mean"] <= r["J_max"] for r in rl["summary"])
    for algo in ("sac", "ppo"):
        saved = json.loads((out / "rl" / algo / "result.json").read_text())
        end = next(
            r for r in rl["summary"] if r["curve"] == algo and r["regime"] == "stationary" and r["budget"] == "end"
        )
        assert end["J_mean"] == pytest.approx(np.mean(saved["J_stationary"]))
    agent = next(r for r in rl["summary"] if r["curve"] == "paper's agent" and r["regime"] == "moving")
    assert agent["seeds"] == N_SEEDS
    final_moving = results["policy"]["trained_on_moving"]["final"]["moving"]["J"]
    assert agent["J_mean"] == pytest.approx(final_moving["mean"], rel=1e-5)
    # the optimum line is the report's achieved open-loop optimum at gamma 0 (noise-free)
    assert "open-loop optimum (achieved, noise-free)" in text
    with open(out / rl["data"], newline="") as f:
        lines = {r["regime"]: float(r["J"]) for r in csv.DictReader(f) if r["curve"].startswith("open-loop optimum")}
    for cond in ("stationary", "moving"):
        assert lines[cond] == pytest.approx(results["optimum"]["gamma0"]["achieved"][cond], rel=1e-6)


@pytest.mark.slow
def test_from_regenerates_the_report_without_training(reproduced, results, jax_env):
    out, _, first_seconds = reproduced
    runs = out / "runs"
    before = {p: p.stat().st_mtime_ns for p in runs.rglob("*") if p.is_file()}
    for gone in ("report.md", "results.json"):
        (out / gone).unlink()
    shutil.rmtree(out / "figures")
    proc, seconds = _run(["--from", str(out), "--rh-iters", "5", "--preset", "tiny"], jax_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "training" not in proc.stderr
    after = {p: p.stat().st_mtime_ns for p in runs.rglob("*") if p.is_file()}
    assert after == before  # no run file written (metrics.csv, checkpoints, final.json)
    assert seconds < first_seconds
    again = json.loads((out / "results.json").read_text())
    for cond in ("stationary", "moving"):
        assert (
            again["policy"]["trained_on_stationary"]["final"][cond]["J"]
            == results["policy"]["trained_on_stationary"]["final"][cond]["J"]
        )
    assert [c["verdict"] for c in again["claims"]] == [c["verdict"] for c in results["claims"]]
    assert again["seeds"] == results["seeds"]  # --from reads however many seeds the runs have
    assert all((out / "figures" / f"{n}.png").is_file() for n in FIGURES)
    assert proc.stdout.strip().splitlines()[-1].startswith(f"report written to {out / 'report.md'}")


# ------------------------------------------------------------------------------------------
# Errors and the training plan (fast)


def test_from_a_directory_without_runs_exits_2_with_one_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--from", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "holds no runs" in lines[0] and str(tmp_path) in lines[0], proc.stderr
    assert not (tmp_path / "report.md").exists()


@pytest.fixture(scope="module")
def script():
    mod = load_script(SCRIPT)
    return mod


def _exit_code(script, argv, capsys):
    from jaxtp.cli.common import run_main

    with pytest.raises(SystemExit) as exc:
        run_main(script.main, argv)
    return exc.value.code, capsys.readouterr().err.strip().splitlines()


def test_user_errors_exit_2(script, tmp_path, capsys):
    (tmp_path / "runs" / "stationary").mkdir(parents=True)
    (tmp_path / "runs" / "stationary" / "config.json").write_text("{}")
    code, err = _exit_code(script, ["--from", str(tmp_path)], capsys)
    assert code == 2 and len(err) == 1 and "moving" in err[0]
    code, err = _exit_code(script, ["--from", str(tmp_path / "nope")], capsys)
    assert code == 2 and len(err) == 1 and "nope" in err[0]
    code, err = _exit_code(script, ["--preset", "huge", "--out", str(tmp_path / "x")], capsys)
    assert code == 2 and "huge" in err[-1]
    code, err = _exit_code(script, ["--override", "iterationz=3", "--out", str(tmp_path / "y")], capsys)
    assert code == 2 and "iterationz" in err[-1]
    code, err = _exit_code(script, ["--override", "iterations=three", "--out", str(tmp_path / "y")], capsys)
    assert code == 2 and "three" in err[-1]
    code, err = _exit_code(script, ["--preset", "tiny", "--rl-steps", "0", "--out", str(tmp_path / "y")], capsys)
    assert code == 2 and len(err) == 1 and "--rl-steps must be a positive integer, got 0" in err[0]
    code, err = _exit_code(script, ["--rl-dir", str(tmp_path / "no-rl"), "--out", str(tmp_path / "y")], capsys)
    assert code == 2 and len(err) == 1 and "no-rl" in err[0]
    code, err = _exit_code(script, ["--preset", "tiny", "--seeds", "0", "--out", str(tmp_path / "y")], capsys)
    assert code == 2 and err == ["error: --seeds must be a positive integer, got 0"]
    code, err = _exit_code(script, ["--preset", "tiny", "--seeds", "65", "--out", str(tmp_path / "y")], capsys)
    assert code == 2 and len(err) == 1 and "at most 64" in err[0]
    code, err = _exit_code(script, ["--from", str(tmp_path), "--seeds", "2"], capsys)
    assert code == 2 and len(err) == 1 and "--from" in err[0]
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_parse_overrides_types_the_values():
    from jaxtp.config import parse_overrides

    assert parse_overrides(["iterations=3", "policy_lr=1e-3", "imagine-sample-policy=false", "targets=mixed"]) == {
        "iterations": 3,
        "policy_lr": 1e-3,
        "imagine_sample_policy": False,
        "targets": "mixed",
    }


class _FakeTraining:
    """Stands in for run_training: records the calls and writes what a real run leaves behind
    (config.json, a checkpoint per iteration reached)."""

    def __init__(self):
        self.calls = []
        self.seeds = set()

    def __call__(self, cfg, run_dir, resume=False, stop_after=None, progress_fn=None, n_seeds=1, **kw):
        from jaxtp.run import checkpoint as ckpt

        run_dir = Path(run_dir)
        assert resume == (run_dir / "config.json").is_file()  # resume exactly when a run exists
        self.calls.append((resume, stop_after))
        self.seeds.add(n_seeds)
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text("{}")
        end = cfg.iterations if stop_after is None else min(stop_after, cfg.iterations)
        ckpt.save(run_dir / "checkpoints", end, {"w": np.zeros(2)}, [], keep=3)
        return {}


def test_training_keeps_an_early_snapshot_and_resumes(script, tmp_path, monkeypatch):
    import jaxtp.run.runner
    from jaxtp.config import preset

    fake = _FakeTraining()
    monkeypatch.setattr(jaxtp.run.runner, "run_training", fake)
    cfg = preset("tiny", iterations=40)
    run = tmp_path / "run"
    script.train_regime(cfg, run, progress=False)
    assert fake.calls == [(False, 20), (True, None)]  # iteration 20: the paper's "early"
    assert [p.name for p in (run / "snapshots").iterdir()] == ["ckpt_000020"]
    fake.calls.clear()
    script.train_regime(cfg, run, progress=False)  # a finished or interrupted run: just resume
    assert fake.calls == [(True, None)]
    # A run interrupted before the early iteration goes on to it first.
    run2 = tmp_path / "run2"
    fake(cfg, run2, stop_after=7)
    fake.calls.clear()
    script.train_regime(cfg, run2, progress=False, n_seeds=3)
    assert fake.calls == [(True, 20), (True, None)]
    assert (run2 / "snapshots" / "ckpt_000020").is_dir()
    assert fake.seeds == {1, 3}  # every call trains the requested seeds


def test_seeds_default_by_preset(script):
    import argparse

    none = argparse.Namespace(seeds=None, from_dir=None)
    assert script.check_seeds(none, "tiny", None) == script.SEEDS_BY_PRESET["tiny"] >= 2
    assert script.check_seeds(none, "quick", None) == script.check_seeds(none, "paper", None) == 3
    assert script.check_seeds(argparse.Namespace(seeds=5, from_dir=None), "tiny", None) == 5


def test_a_report_from_existing_runs_names_the_preset_they_were_trained_with(tmp_path):
    trained_with = load_script(SCRIPT)._trained_with
    dirs = {r: tmp_path / r for r in ("stationary", "moving")}
    for d in dirs.values():
        d.mkdir()
        (d / "config.json").write_text(json.dumps({"config": {}, "seeds": 3, "preset": "quick"}))
    assert trained_with(dirs) == "from existing runs, trained with the quick preset"
    (dirs["moving"] / "config.json").write_text(json.dumps({"config": {}, "seeds": 3, "preset": "paper"}))
    assert trained_with(dirs) is None  # two presets: the report says only "from existing runs"
    (dirs["moving"] / "config.json").unlink()
    assert trained_with(dirs) is None
