"""scripts/bf16_gate.py: the per-seed quality gate on hand-made metrics files."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import load_script

ROOT = Path(__file__).resolve().parents[1]
bf16_gate = load_script(ROOT / "scripts" / "bf16_gate.py")


def _run(tmp_path, name, rows):
    d = tmp_path / name
    d.mkdir()
    with (d / "metrics.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["iteration", "seed", "J_stationary", "pred_mse_1step"])
        w.writeheader()
        for it, seed, J, mse in rows:
            w.writerow({"iteration": it, "seed": seed, "J_stationary": J, "pred_mse_1step": mse})
    return d


def test_gate_reads_the_last_iteration_and_checks_mean_worst_and_mse(tmp_path):
    fp32 = _run(tmp_path, "fp32", [(1, 0, 9.0, 1.0), (2, 0, 0.40, 1e-5), (2, 1, 0.50, 2e-5)])
    ok = _run(tmp_path, "ok", [(2, 0, 0.41, 2.9e-5), (2, 1, 0.51, 1e-5)])  # +2.5 % / +2 %, ratio 2.9
    res = bf16_gate.gate(bf16_gate.final_per_seed(fp32)[1], bf16_gate.final_per_seed(ok)[1], 0.05, 3.0)
    assert res["holds"] and res["mean_J"] == pytest.approx([0.45, 0.46])
    assert res["per_seed"][0]["mse_ratio"] == pytest.approx(2.9)
    worse = _run(tmp_path, "worse", [(2, 0, 0.40, 1e-5), (2, 1, 0.53, 2e-5)])  # worst +6 %, mean +2.2 %
    res = bf16_gate.gate(bf16_gate.final_per_seed(fp32)[1], bf16_gate.final_per_seed(worse)[1], 0.05, 3.0)
    assert res["checks"] == {"mean_J": True, "worst_J": False, "mse_1step": True} and not res["holds"]
    mse = _run(tmp_path, "mse", [(2, 0, 0.40, 3.1e-5), (2, 1, 0.50, 2e-5)])
    assert not bf16_gate.gate(bf16_gate.final_per_seed(fp32)[1], bf16_gate.final_per_seed(mse)[1], 0.05, 3.0)["holds"]


def test_gate_script_refuses_runs_that_end_at_different_iterations(tmp_path):
    a = _run(tmp_path, "a", [(2, 0, 0.4, 1e-5)])
    b = _run(tmp_path, "b", [(1, 0, 0.4, 1e-5)])
    proc = subprocess.run(
        [sys.executable, "scripts/bf16_gate.py", "--fp32", str(a), "--bf16", str(b)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "different iterations" in proc.stderr
    proc = subprocess.run(
        [sys.executable, "scripts/bf16_gate.py", "--fp32", str(a), "--bf16", str(tmp_path / "none")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "no metrics.csv" in proc.stderr
