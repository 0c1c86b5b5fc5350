"""Non-finite numbers: a NaN/Inf gradient or loss never reaches the parameters, every such update
is counted in the metrics, and ``max_bad_updates`` of them in a row stop the run with a message
naming the model, the iteration and the last finite loss, the checkpoints staying valid."""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp import checkpoint as ckpt
from jaxtp import faults
from jaxtp.config import preset
from jaxtp.runner import bad_update_message, initial_state
from jaxtp.train import optimizer
from jaxtp.validation import ConfigError

ROOT = Path(__file__).resolve().parents[1]


# --- the fault switch ---------------------------------------------------------------------


def test_fault_spec_parsing():
    got = faults.parse("nan_transition_grad:2, nan_policy_loss:4+,kill_in_checkpoint:3-5")
    assert got == (
        faults.Fault("nan_transition_grad", 2, 2),
        faults.Fault("nan_policy_loss", 4, None),
        faults.Fault("kill_in_checkpoint", 3, 5),
    )
    assert [got[1].hits(i) for i in (3, 4, 100)] == [False, True, True]
    assert faults.parse("") == ()
    for bad in ("nan_transition:1", "nan_policy_grad", "nan_policy_grad:x", "nan_policy_grad:0", "nan_policy_grad:5-2"):
        with pytest.raises(ConfigError, match="JAXTP_FAULT"):
            faults.parse(bad)


def _quadratic(params, key):
    return jnp.sum(params["w"] ** 2), ()


@pytest.mark.parametrize("kind", ["grad", "loss"])
def test_wrap_loss_injects_nan_only_in_its_iterations(monkeypatch, kind):
    monkeypatch.setenv(faults.ENV, f"nan_transition_{kind}:3")
    wrapped = faults.wrap_loss("transition", _quadratic, jnp.int32(2))  # iteration 3 in progress
    (loss, _), grads = jax.value_and_grad(wrapped, has_aux=True)({"w": jnp.ones(3)}, None)
    assert math.isfinite(loss) == (kind == "grad")
    assert not np.isfinite(np.asarray(grads["w"])).any()
    clean = faults.wrap_loss("transition", _quadratic, jnp.int32(3))  # iteration 4: untouched
    (loss, _), grads = jax.value_and_grad(clean, has_aux=True)({"w": jnp.ones(3)}, None)
    assert float(loss) == 3.0 and np.array_equal(np.asarray(grads["w"]), np.full(3, 2.0))
    assert faults.wrap_loss("policy", _quadratic, jnp.int32(2)) is _quadratic  # other model: no hook


def test_no_fault_leaves_the_loss_function_alone(monkeypatch):
    monkeypatch.delenv(faults.ENV, raising=False)
    assert faults.wrap_loss("transition", _quadratic, 0) is _quadratic


# --- the optimizer never applies a non-finite update ---------------------------------------


@pytest.mark.parametrize("grad_clip", [0.0, 1.0])
def test_optimizer_discards_and_counts_non_finite_updates(grad_clip):
    cfg = preset("tiny", grad_clip=grad_clip)
    tx = optimizer(1e-2, cfg)
    params = {"w": jnp.arange(3.0), "b": jnp.ones(())}
    state = tx.init(params)
    step = jax.jit(lambda g, s, p: tx.update(g, s, p))
    bad = {"w": jnp.array([1.0, jnp.nan, 1.0]), "b": jnp.array(jnp.inf)}
    p = params
    for _ in range(200):  # far more than any max_bad_updates: never given up on
        updates, state = step(bad, state, p)
        p = jax.tree.map(lambda a, u: a + u, p, updates)
    for a, b in zip(jax.tree.leaves(p), jax.tree.leaves(params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(state.notfinite_count) == 200 and int(state.total_notfinite) == 200
    updates, state = step({"w": jnp.ones(3), "b": jnp.ones(())}, state, p)
    assert np.all(np.asarray(updates["w"]) != 0)
    assert int(state.notfinite_count) == 0 and int(state.total_notfinite) == 200


# --- the stop rule --------------------------------------------------------------------------


def _row(it, seed=0, t_loss=1.0, t_bad=0, p_loss=2.0, p_bad=0):
    return {"iteration": it, "seed": seed, "transition_loss": t_loss, "transition_notfinite_count": float(t_bad),
            "policy_loss": p_loss, "policy_notfinite_count": float(p_bad)}


def test_bad_update_message():
    cfg = preset("tiny", max_bad_updates=5)
    rows = [_row(1, t_loss=0.5), _row(2, t_loss=0.25, t_bad=4)]
    assert bad_update_message(cfg, rows, 2) is None
    rows.append(_row(3, t_loss=float("nan"), t_bad=5))
    msg = bad_update_message(cfg, rows, 3)
    assert msg.startswith("transition model: 5 consecutive non-finite updates (max_bad_updates 5) at iteration 3")
    assert "last finite transition loss 0.25 at iteration 2" in msg
    multi = [_row(1, seed=0), _row(1, seed=1, p_loss=float("nan"), p_bad=7)]
    msg = bad_update_message(cfg, multi, 1)
    assert "policy model: 7 consecutive" in msg and "at iteration 1 (seed 1)" in msg


# --- end to end: injected faults in a real run ---------------------------------------------


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory):
    """scripts/train.py on tiny with NaN transition gradients in iteration 2 (8 updates: under
    the limit of 9) and NaN policy losses from iteration 4 on (16 in a row by iteration 5)."""
    run = tmp_path_factory.mktemp("nonfinite") / "run"
    env = {**os.environ, faults.ENV: "nan_transition_grad:2,nan_policy_loss:4+"}
    res = subprocess.run(
        [sys.executable, "scripts/train.py", "--preset", "tiny", "--iterations", "6", "--max-bad-updates", "9",
         "--keep", "10", "--out", str(run), "--no-progress"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )
    with open(run / "metrics.csv") as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    cfg = preset("tiny", iterations=6, max_bad_updates=9)
    template = initial_state(cfg, 0)
    states = {p.name: ckpt.restore(p, template)[0] for p in ckpt.list_checkpoints(run / "checkpoints")}
    return res, run, rows, states


@pytest.mark.slow
def test_persistent_fault_stops_with_the_promised_message(faulty_run):
    res, run, rows, states = faulty_run
    assert res.returncode == 3, res.stderr
    last = res.stderr.strip().splitlines()[-1]
    loss3 = next(r["policy_loss"] for r in rows if r["iteration"] == 3)
    assert last.startswith("stopped: policy model: 16 consecutive non-finite updates (max_bad_updates 9) "
                           "at iteration 5;")
    assert f"last finite policy loss {loss3:.6g} at iteration 3" in last
    assert f"the checkpoints in {run / 'checkpoints'} are intact" in last
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4, 5]  # stopped before iteration 6
    assert not (run / "final.json").exists()
    assert sorted(states) == [f"ckpt_00000{i}" for i in (1, 2, 3, 4)]  # the bad iteration 5 not saved


@pytest.mark.slow
def test_bad_updates_are_counted(faulty_run):
    _, _, rows, _ = faulty_run
    t_total = [r["transition_total_notfinite"] for r in rows]
    t_count = [r["transition_notfinite_count"] for r in rows]
    p_count = [r["policy_notfinite_count"] for r in rows]
    assert t_total == [0, 8, 8, 8, 8] and t_count == [0, 8, 0, 0, 0]
    assert p_count == [0, 0, 0, 8, 16] and [r["policy_total_notfinite"] for r in rows] == p_count
    assert math.isfinite(rows[1]["transition_loss"])  # a gradient fault: the loss itself was finite
    assert all(math.isnan(r["policy_loss"]) for r in rows[3:])


@pytest.mark.slow
def test_discarded_updates_leave_parameters_finite_and_unchanged(faulty_run):
    _, _, _, states = faulty_run
    leaves = lambda tree: [np.asarray(x) for x in jax.tree.leaves(tree)]  # noqa: E731
    for state in states.values():
        for x in leaves((state.transition_params, state.policy_params, state.transition_opt, state.policy_opt)):
            assert np.all(np.isfinite(x)) if x.dtype.kind == "f" else True
    s1, s2, s3, s4 = (states[f"ckpt_00000{i}"] for i in (1, 2, 3, 4))
    # iteration 2: every transition update was discarded (Adam's moments too); the policy learned
    for a, b in zip(leaves(s1.transition_params), leaves(s2.transition_params)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(leaves(s1.transition_opt.inner_state), leaves(s2.transition_opt.inner_state)):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in zip(leaves(s1.policy_params), leaves(s2.policy_params)))
    # iteration 3 learned again; iteration 4's policy updates were all discarded
    assert any(not np.array_equal(a, b) for a, b in zip(leaves(s2.transition_params), leaves(s3.transition_params)))
    for a, b in zip(leaves(s3.policy_params), leaves(s4.policy_params)):
        np.testing.assert_array_equal(a, b)
