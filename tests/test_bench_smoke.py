"""`make bench` harness in its seconds-long smoke mode: every promised figure, finite and positive.
(No test asserts a time.)"""

import json
import math
import subprocess
import sys
from pathlib import Path

import jax
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.run import EXTRA_KEYS, KEYS  # noqa: E402

REQUIRED = (
    "env_steps_per_s",
    "env_steps_per_s_with_policy",
    "alg2_batch_s",
    "alg3_batch_s",
    "alg2_batch_s_window50",
    "alg3_batch_s_window50",
    "iteration_s",
    "iteration_s_window50",
    "paper_run_s_extrapolated",
    "fp32_peak_gflops",
    "bf16_peak_gflops",
    "alg2_fraction_of_fp32_peak",
    "alg3_fraction_of_fp32_peak",
    "compile_s",
    "peak_rss_mb",
    "gamma_sweep_s",
    "iteration_s_bf16",
    "paper_run_s_extrapolated_bf16",
    "alg2_fraction_of_bf16_peak",
    "alg3_fraction_of_bf16_peak",
)


def test_bench_table_covers_every_required_figure():
    assert set(REQUIRED) <= set(KEYS + EXTRA_KEYS)


@pytest.mark.slow
def test_bench_smoke_writes_every_figure(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "benchmarks/run.py", "--smoke", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(out.read_text())
    for key in REQUIRED + EXTRA_KEYS:
        assert isinstance(res[key], (int, float)) and math.isfinite(res[key]) and res[key] > 0, (key, res.get(key))
    for key in res:  # the peaks are best-of-N across the run: no workload is faster than them
        if "_fraction_of_" in key:
            assert res[key] <= 1.0, (key, res[key])
    assert res["device"].startswith(jax.devices()[0].platform), res["device"]
    for key in ("cpu", "cores", "jax", "jaxlib", "device_kind"):
        assert res["machine"][key], key
    for name, d in res["detail"].items():
        assert d["min"] <= d["median"] <= d["max"], name
        assert d["compile_s"] > 0, name
    assert "alg2_batch_s" in proc.stdout  # the readable table
