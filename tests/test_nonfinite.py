"""Non-finite numbers: a NaN/Inf gradient or loss never reaches the parameters, every such update
is counted in the metrics, and ``max_bad_updates`` of them in a row stop the run with a message
naming the model, the iteration and the last finite loss, the checkpoints staying valid."""

from __future__ import annotations

import csv
import errno
import math
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxtp.config import preset
from jaxtp.run import checkpoint as ckpt
from jaxtp.run import faults
from jaxtp.run.runner import bad_update_message
from jaxtp.train import init_train_state, initial_state, jit_iteration, optimizer
from jaxtp.validation import ConfigError

ROOT = Path(__file__).resolve().parents[1]
E2E_CFG = preset("tiny", iterations=3)  # the runner tests' config: the clean iteration compiles once per session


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


def _hooked_quadratic(hook, model):
    """``params, iteration -> hook(model, sum(w ** 2), iteration)``."""
    return lambda params, iteration: hook(model, jnp.sum(params["w"] ** 2), iteration)


@pytest.mark.parametrize("kind", ["grad", "loss"])
def test_loss_hook_injects_nan_only_in_its_iterations(kind):
    hook = faults.loss_hook(faults.parse(f"nan_transition_{kind}:3"))
    assert hook is not None
    w = {"w": jnp.ones(3)}
    loss, grads = jax.value_and_grad(_hooked_quadratic(hook, "transition"))(w, jnp.int32(3))
    assert math.isfinite(loss) == (kind == "grad")
    assert not np.isfinite(np.asarray(grads["w"])).any()
    for model, iteration in (("transition", 4), ("policy", 3)):  # another iteration, another model: untouched
        loss, grads = jax.value_and_grad(_hooked_quadratic(hook, model))(w, jnp.int32(iteration))
        assert float(loss) == 3.0 and np.array_equal(np.asarray(grads["w"]), np.full(3, 2.0))


def test_hooks_exist_only_for_their_faults():
    assert faults.loss_hook(()) is None and faults.before_publish(()) is None
    assert faults.loss_hook(faults.parse("kill_in_checkpoint:1,enospc_checkpoint:2")) is None
    assert faults.before_publish(faults.parse("nan_policy_loss:1+")) is None
    # equal fault sets give equal (hashable) hooks: one compiled iteration for both
    a, b = (faults.loss_hook(faults.parse("nan_policy_loss:2+")) for _ in range(2))
    assert a == b and hash(a) == hash(b) and a != faults.loss_hook(faults.parse("nan_policy_loss:3+"))


def test_checkpoint_hook_fails_only_its_iteration():
    hook = faults.before_publish(faults.parse("enospc_checkpoint:2"))
    assert hook is not None
    hook(1)
    hook(3)
    with pytest.raises(OSError) as exc:
        hook(2)
    assert exc.value.errno == errno.ENOSPC


def test_loss_hook_is_part_of_the_jit_cache_key():
    """Two different hooks give two compiled iterations with different results; an equal hook
    reuses the compiled one. NaN policy losses in iteration 1 discard all its policy updates."""
    cfg = E2E_CFG
    hook = faults.loss_hook(faults.parse("nan_policy_loss:1"))
    clean, hooked = jit_iteration(cfg, 0), jit_iteration(cfg, 0, hook)
    assert hooked is not clean
    assert jit_iteration(cfg, 0, faults.loss_hook(faults.parse("nan_policy_loss:1"))) is hooked
    _, m_clean = clean(init_train_state(cfg, jax.random.PRNGKey(0)))  # (the state is donated)
    _, m_hooked = hooked(init_train_state(cfg, jax.random.PRNGKey(0)))
    assert float(m_clean["policy_total_notfinite"]) == 0
    assert float(m_hooked["policy_total_notfinite"]) == cfg.policy_batches and math.isnan(m_hooked["policy_loss"])
    assert float(m_hooked["transition_loss"]) == float(m_clean["transition_loss"])  # upsilon: the same updates
    assert float(m_hooked["J_stationary"]) != float(m_clean["J_stationary"])  # pi did not learn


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
    assert isinstance(state, optax.ApplyIfFiniteState)
    assert int(state.notfinite_count) == 200 and int(state.total_notfinite) == 200
    updates, state = step({"w": jnp.ones(3), "b": jnp.ones(())}, state, p)
    assert np.all(np.asarray(updates["w"]) != 0)
    assert int(state.notfinite_count) == 0 and int(state.total_notfinite) == 200


# --- the stop rule --------------------------------------------------------------------------


def _row(it, seed=0, t_loss=1.0, t_bad=0, p_loss=2.0, p_bad=0):
    return {
        "iteration": it,
        "seed": seed,
        "transition_loss": t_loss,
        "transition_notfinite_count": float(t_bad),
        "policy_loss": p_loss,
        "policy_notfinite_count": float(p_bad),
    }


def test_bad_update_message():
    cfg = preset("tiny", max_bad_updates=5)
    rows = [_row(1, t_loss=0.5), _row(2, t_loss=0.25, t_bad=4)]
    assert bad_update_message(cfg, rows, 2) is None
    rows.append(_row(3, t_loss=float("nan"), t_bad=5))
    msg = bad_update_message(cfg, rows, 3)
    assert msg is not None
    assert msg.startswith("transition model: 5 consecutive non-finite updates (max_bad_updates 5) at iteration 3")
    assert "last finite transition loss 0.25 at iteration 2" in msg
    multi = [_row(1, seed=0), _row(1, seed=1, p_loss=float("nan"), p_bad=7)]
    msg = bad_update_message(cfg, multi, 1)
    assert msg is not None
    assert "policy model: 7 consecutive" in msg and "at iteration 1 (seed 1)" in msg


# --- end to end: injected faults in a real run ---------------------------------------------


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory):
    """scripts/train.py on tiny with NaN transition gradients in iteration 2 (8 updates: under
    the limit of 9) and NaN policy losses from iteration 4 on (16 in a row by iteration 5)."""
    run = tmp_path_factory.mktemp("nonfinite") / "run"
    env = {**os.environ, faults.ENV: "nan_transition_grad:2,nan_policy_loss:4+"}
    res = subprocess.run(
        [
            sys.executable,
            "scripts/train.py",
            "--preset",
            "tiny",
            "--iterations",
            "6",
            "--max-bad-updates",
            "9",
            "--keep",
            "10",
            "--out",
            str(run),
            "--no-progress",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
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
    assert last.startswith(
        "stopped: policy model: 16 consecutive non-finite updates (max_bad_updates 9) at iteration 5;"
    )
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

    def leaves(tree):
        return [np.asarray(x) for x in jax.tree.leaves(tree)]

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
