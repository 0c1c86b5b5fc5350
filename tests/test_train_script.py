"""scripts/train.py end to end (subprocesses: each pays a JAX import, so only a few) and its
argument handling in-process: the promised files and JSON, and exit status 2 with one line
naming the bad value."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import load_script

from jaxtp.cli.common import run_main
from jaxtp.run.runner import FINAL_KEYS

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "train.py"
FINAL = {"iterations", *FINAL_KEYS, "wall_s"}


def _run(*args, timeout=300):
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


@pytest.fixture(scope="module")
def train_main():
    mod = load_script(SCRIPT)
    return mod.main


@pytest.mark.slow
def test_tiny_two_iterations_json_and_files(tmp_path):
    out = tmp_path / "run"
    proc = _run("--preset", "tiny", "--iterations", "2", "--out", str(out), "--json", "--json-progress")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("\n") == 1  # stdout is exactly one JSON object
    progress = [json.loads(line) for line in proc.stderr.splitlines() if line.startswith("{")]
    assert [p["iteration"] for p in progress] == [1, 2]  # --json-progress: one object per iteration
    printed = json.loads(proc.stdout)
    assert set(printed) == FINAL
    assert printed["iterations"] == 2 and printed["wall_s"] > 0
    assert all(isinstance(printed[k], float) and printed[k] > 0 for k in FINAL_KEYS)
    assert json.loads((out / "final.json").read_text()) == printed
    saved = json.loads((out / "config.json").read_text())
    assert saved["seeds"] == 1 and saved["config"]["iterations"] == 2 and saved["config"]["transition_hidden"] == 32
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == [1, 2]
    assert float(rows[-1]["J_stationary"]) == printed["J_stationary"]
    assert [float(r["J_stationary"]) for r in rows] == [p["J_stationary"] for p in progress]
    assert {"transition_loss", "policy_loss", "pred_mse_1step", "pred_mse_ar", "wall_s"} <= set(rows[0])
    ckpts = sorted(p.name for p in (out / "checkpoints").iterdir() if p.name.startswith("ckpt_"))
    assert ckpts and ckpts[-1] == "ckpt_000002"
    assert not (out / ".lock").exists()  # released


# The config checks happen before any JAX work, so these are cheap in-process.
BAD = [
    (["--transition-batch-size", "0"], ["transition_batch_size", "0"]),
    (["--policy-lr", "-0.001"], ["policy_lr", "-0.001"]),
    (["--transition-lr", "-1"], ["transition_lr", "-1"]),
    (["--warmup-steps", "150", "--unroll-steps", "60"], ["150", "60", "200"]),  # w + r > T
    (["--preset", "nonsense"], ["nonsense"]),
    (["--seeds", "0"], ["--seeds", "0"]),
    (["--targets", "sideways"], ["sideways"]),
    (["--episode-steps", "abc"], ["abc"]),
]


@pytest.mark.parametrize("argv, shown", BAD)
def test_bad_config_values_exit_2_with_one_line(train_main, capsys, tmp_path, argv, shown):
    with pytest.raises(SystemExit) as exc:
        run_main(
            train_main,
            ["--preset", "tiny", "--out", str(tmp_path / "r"), *argv]
            if argv[0] != "--preset"
            else [*argv, "--out", str(tmp_path / "r")],
        )
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    for s in shown:
        assert s in lines[0], lines[0]
    assert not (tmp_path / "r" / "config.json").exists()  # nothing written


@pytest.mark.parametrize("what", ["missing", "empty"])
def test_resume_on_a_directory_without_a_run_exits_2(train_main, capsys, tmp_path, what):
    out = tmp_path / "nothing" if what == "missing" else tmp_path
    with pytest.raises(SystemExit) as exc:
        run_main(train_main, ["--out", str(out), "--resume"])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and str(out) in lines[0]
    assert what == "empty" or not out.exists()  # not created


SLOW = pytest.mark.slow  # each subprocess pays a JAX import; one stays in the fast set


@pytest.mark.parametrize(
    "args, shown",
    [
        pytest.param(["--preset", "tiny", "--transition-batch-size", "0"], "transition_batch_size", marks=SLOW),
        pytest.param(
            ["--preset", "tiny", "--warmup-steps", "150", "--unroll-steps", "60"],
            "warmup_steps + unroll_steps",
            marks=SLOW,
        ),
        pytest.param(["--preset", "tiny", "--policy-lr", "-0.5"], "-0.5", marks=SLOW),
        pytest.param(["--preset", "unknown-preset"], "unknown-preset", marks=SLOW),
        (["--resume"], "OUT"),  # a directory that holds no run
    ],
)
def test_subprocess_bad_input_exit_2_without_traceback(tmp_path, args, shown):
    out = tmp_path / "OUT"
    proc = _run(*args, "--out", str(out), timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert shown in lines[0] and "Traceback" not in proc.stderr
