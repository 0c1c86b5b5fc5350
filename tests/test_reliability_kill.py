"""Kill anywhere, lose nothing: scripts/train.py killed with SIGKILL at different moments (in an
iteration, inside a checkpoint write) and resumed ends with exactly the metrics and parameters of
an uninterrupted run; SIGTERM checkpoints the current iteration and exits 143 saying how to resume.

The subprocesses share a persistent compilation cache (``$JAX_COMPILATION_CACHE_DIR``, which
``make test`` sets, else a temporary directory) so that at most the first one compiles."""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jaxtp.run import checkpoint as ckpt
from jaxtp.run.signals import StopFlag

ROOT = Path(__file__).resolve().parents[1]
ITERATIONS = 5
TRAIN = [
    sys.executable,
    "scripts/train.py",
    "--preset",
    "tiny",
    "--iterations",
    str(ITERATIONS),
    "--checkpoint-every",
    "1",
    "--no-progress",
]
RESUME = [sys.executable, "scripts/train.py", "--resume", "--no-progress"]


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    e = {k: v for k, v in os.environ.items() if k != "JAXTP_FAULT"}
    e.setdefault("JAX_COMPILATION_CACHE_DIR", str(tmp_path_factory.mktemp("jax_cache")))  # make test sets one
    e.update(JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="-1")
    return e


def start(args, env, **extra_env):
    return subprocess.Popen(
        args, cwd=ROOT, env={**env, **extra_env}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def finish(proc, timeout=300):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def outcome(run: Path) -> dict:
    """What must not depend on interruptions: metrics (but wall_s), final.json (but wall_s), and
    the bytes of the final state (both models, both optimizers, memory, key, iteration)."""
    with open(run / "metrics.csv") as f:
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]
    final = {k: v for k, v in json.loads((run / "final.json").read_text()).items() if k != "wall_s"}
    newest = ckpt.list_checkpoints(run / "checkpoints")[-1]
    manifest = ckpt.verify(newest)
    metrics = [{k: v for k, v in r.items() if k != "wall_s"} for r in manifest["metrics"]]
    return {
        "rows": rows,
        "final": final,
        "checkpoint": newest.name,
        "state_sha256": manifest["sha256"],
        "checkpoint_metrics": metrics,
    }


def wait_for(proc, predicate, timeout=300.0, poll=0.005):
    t_end = time.time() + timeout
    while not predicate():
        assert proc.poll() is None, f"training ended early: {proc.communicate()}"
        assert time.time() < t_end, "timed out"
        time.sleep(poll)


def resume(run: Path, env) -> str:
    code, _, err = finish(start([*RESUME, "--out", str(run)], env))
    assert code == 0, err
    return err


@pytest.fixture(scope="module")
def reference(env, tmp_path_factory):
    run = tmp_path_factory.mktemp("reference") / "run"
    code, _, err = finish(start([*TRAIN, "--out", str(run)], env))
    assert code == 0, err
    ref = outcome(run)
    assert [r["iteration"] for r in ref["rows"]] == [str(i) for i in range(1, ITERATIONS + 1)]
    assert ref["checkpoint"] == f"ckpt_{ITERATIONS:06d}"
    return ref


def has_checkpoint(run: Path, iteration: int):
    return lambda: (run / "checkpoints" / f"ckpt_{iteration:06d}").is_dir()


def kill_after_checkpoint(run: Path, env, iteration: int, max_delay: float, args) -> float:
    """Start ``args``, SIGKILL it ``U(0, max_delay)`` s after checkpoint ``iteration`` appears
    (so in the middle of the next iteration or its checkpoint); returns the delay."""
    proc = start(args, env)
    wait_for(proc, has_checkpoint(run, iteration))
    delay = random.uniform(0.0, max_delay)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    code, _, _ = finish(proc)
    assert code == -signal.SIGKILL, f"not killed (delay {delay:.3f} s)"
    assert not (run / "final.json").exists()
    assert (run / ".lock").exists()  # left behind: must be recognised as stale
    return delay


@pytest.mark.slow
def test_sigkill_right_after_the_first_checkpoint_then_resume_matches(reference, env, tmp_path):
    run = tmp_path / "run"
    kill_after_checkpoint(run, env, 1, 0.0, [*TRAIN, "--out", str(run)])
    assert "resuming from" in resume(run, env)
    assert outcome(run) == reference


@pytest.mark.slow
def test_sigkill_inside_a_checkpoint_write_and_later_mid_iteration(reference, env, tmp_path):
    run = tmp_path / "run"
    code, _, err = finish(start([*TRAIN, "--out", str(run)], env, JAXTP_FAULT="kill_in_checkpoint:2"))
    assert code == -signal.SIGKILL, err
    entries = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert len(entries) == 2 and entries[0].startswith(".tmp-ckpt_000002") and entries[1] == "ckpt_000001"
    # The resumed run is killed again, a random moment after checkpoint 3.
    delay = kill_after_checkpoint(run, env, 3, 0.15, [*RESUME, "--out", str(run)])
    assert not [p for p in (run / "checkpoints").iterdir() if p.name.startswith(".tmp-ckpt_000002")]
    assert "resuming from" in resume(run, env)
    assert outcome(run) == reference, f"differs after a kill {delay:.3f} s after checkpoint 3"
    assert not [p for p in (run / "checkpoints").iterdir() if p.name.startswith(".")]  # scraps removed


@pytest.mark.slow
def test_sigterm_checkpoints_exits_with_resume_hint(reference, env, tmp_path):
    run = tmp_path / "run"
    # Checkpoints every 4 iterations: the one written on SIGTERM is due to the signal.
    proc = start([*TRAIN, "--out", str(run), "--checkpoint-every", "4"], env)
    wait_for(proc, lambda: (run / "metrics.csv").exists() and len((run / "metrics.csv").read_text().splitlines()) >= 2)
    proc.send_signal(signal.SIGTERM)
    code, _, err = finish(proc)
    assert code == 128 + signal.SIGTERM, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("stopped: stopped by SIGTERM after iteration "), last
    stopped_at = int(last.split("after iteration ")[1].split()[0])
    assert 1 < stopped_at <= ITERATIONS
    assert f"resume with: python scripts/train.py --out {run} --resume" in last
    assert [p.name for p in ckpt.list_checkpoints(run / "checkpoints")][-1] == f"ckpt_{stopped_at:06d}"
    assert not (run / ".lock").exists()
    resume(run, env)
    assert outcome(run) == reference


def test_stop_flag_defers_the_first_signal_and_not_the_second():
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with StopFlag() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        assert stop.signum == signal.SIGINT and stop.name == "SIGINT"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
