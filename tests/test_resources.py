"""The resource estimate (``jaxtp.resources``): its terms against hand counts, the refusal that
names the biggest term, ``train.py --dry-run``, and (slow) the estimate against the peak RSS
measured on two configs, within the factor the README states (1.5)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import load_script

from jaxtp import flops, resources
from jaxtp.cli.common import run_main
from jaxtp.config import preset
from jaxtp.validation import ConfigError

ROOT = Path(__file__).resolve().parents[1]
FACTOR = 1.5  # README, "Resources": the estimate is within this factor of the measured peak RSS


def test_terms_against_hand_counts():
    cfg = preset("tiny")  # M = 60, T = 200, H = P = 32, N = 16, w = 30, r = 20
    terms = resources.memory_terms(cfg, 1)
    episode = 201 * 8 + 200 * 2  # obs and target [T+1, 4], action [T, 2]
    assert terms["episode memory"] == resources.STATE_COPIES * 60 * episode * 4
    assert terms["transition batch activations"] == 16 * (200 * 32 * resources.TRANSITION_ACTIVATIONS + episode) * 4
    rollouts = 6  # offsets 0, 30, ..., 150 whose 50 steps fit in 200
    assert len(cfg.rollout_starts) == rollouts
    expected_policy = 16 * rollouts * 20 * 64 * resources.POLICY_ACTIVATIONS + 16 * episode
    assert terms["policy batch activations"] == expected_policy * 4
    batches = max(terms["transition batch activations"], terms["policy batch activations"])
    resident = terms["runtime"] + terms["episode memory"] + terms["parameters and Adam state"]
    assert resources.estimate(cfg).peak_bytes == resident + terms["evaluation episodes"] + batches
    three = resources.memory_terms(cfg, 3)
    assert all(three[k] == 3 * terms[k] for k in terms if k != "runtime")  # seeds scale every array


def test_iteration_flops_and_time():
    cfg = preset("paper")
    est = resources.estimate(cfg)
    assert est.iteration_flops == 30 * flops.alg2_batch(cfg) + 30 * flops.alg3_batch(cfg)
    steps = 30 * 2 * 200 + 30 * (30 + 40) + 200 + (2 * 200 + 30 + 100)
    assert resources.sequential_steps(cfg) == steps
    assert est.iteration_s == pytest.approx(est.iteration_flops / resources.PEAK_FLOPS + steps * resources.STEP_S)
    assert est.run_s == pytest.approx(150 * est.iteration_s)
    assert resources.estimate(cfg, 4).iteration_flops == 4 * est.iteration_flops


def test_refusals_name_the_biggest_term_and_the_limits(monkeypatch):
    est = resources.estimate(preset("tiny", memory_size=2_000_000))
    assert est.biggest()[0] == "episode memory"
    monkeypatch.setenv("JAXTP_MEMORY_AVAILABLE", "4G")
    with pytest.raises(ConfigError, match=r"but 4 GB is available .*the biggest term is the episode memory"):
        resources.check_fits(est)
    resources.check_fits(resources.estimate(preset("tiny")))
    monkeypatch.setenv("JAXTP_MEMORY_AVAILABLE", "1T")
    monkeypatch.setenv("JAXTP_TIME_LIMIT_S", "1")
    with pytest.raises(ConfigError, match=r"150 iterations .* \$JAXTP_TIME_LIMIT_S allows 1 s"):
        resources.check_fits(resources.estimate(preset("paper")))
    for name, bad in (("JAXTP_TIME_LIMIT_S", "-3"), ("JAXTP_MEMORY_AVAILABLE", "lots")):
        monkeypatch.setenv(name, bad)
        with pytest.raises(ConfigError, match=name):
            resources.check_fits(est)


def test_parse_bytes():
    assert resources.parse_bytes("6G", "x") == 6 * 2**30
    assert resources.parse_bytes("512m", "x") == 512 * 2**20
    assert resources.parse_bytes("1000", "x") == 1000
    with pytest.raises(ConfigError):
        resources.parse_bytes("-1G", "x")


@pytest.fixture(scope="module")
def train_main():
    return load_script(ROOT / "scripts" / "train.py").main


def test_dry_run_prints_the_estimate_and_writes_nothing(train_main, capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("JAXTP_MEMORY_AVAILABLE", "1G")
    argv = ["--preset", "tiny", "--out", str(tmp_path / "r"), "--memory-size", "100000", "--dry-run"]
    with pytest.raises(SystemExit) as exc:
        run_main(train_main, argv)
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("estimated peak memory ") and "estimated time per iteration" in out
    assert "does NOT fit (training would be refused)" in out
    with pytest.raises(SystemExit) as exc:
        run_main(train_main, [*argv, "--json"])
    payload = json.loads(capsys.readouterr().out)
    expected = resources.estimate(preset("tiny", memory_size=100000))
    assert payload["peak_bytes"] == expected.peak_bytes and payload["fits"] is False
    assert payload["available_bytes"] == 2**30 and set(payload["terms"]) == set(expected.terms)
    assert not (tmp_path / "r").exists()


MEASURE = """
import resource, subprocess, sys
proc = subprocess.run(sys.argv[1:], capture_output=True, text=True)
print(proc.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)
sys.stderr.write(proc.stderr[-2000:])
"""
CONFIGS = {
    "tiny": [],  # the runtime dominates
    "mid": ["--memory-size", "40000", "--transition-batch-size", "256", "--transition-hidden", "64"],  # the memory
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CONFIGS))
def test_estimate_against_measured_peak_rss(name, tmp_path):
    flags = ["--preset", "tiny", "--iterations", "2", *CONFIGS[name]]
    res = subprocess.run(
        [sys.executable, "-c", MEASURE, sys.executable, str(ROOT / "scripts" / "train.py"), *flags, "--no-progress"]
        + ["--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=900,
        # an empty compilation cache: the run compiles, as the estimate's runtime term assumes
        env={k: v for k, v in os.environ.items() if not k.startswith("JAXTP_")}
        | {"JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax_cache")},
    )
    code, peak = map(int, res.stdout.split())
    assert code == 0, res.stderr
    est = resources.estimate(load_script(ROOT / "scripts" / "train.py").config_from_args(_args(flags)))
    ratio = est.peak_bytes / peak
    print(f"{name}: estimated {est.peak_bytes / 2**20:.0f} MB, measured peak RSS {peak / 2**20:.0f} MB")
    assert 1 / FACTOR <= ratio <= FACTOR, (name, est.peak_bytes, peak)


def _args(flags):
    return load_script(ROOT / "scripts" / "train.py").build_parser().parse_args(flags)
