"""Issue 14's cases of input that must be refused before it costs memory or time: sizes nobody
can afford (refused by the resource estimate, naming its biggest term, before config.json is
written), integers beyond int32, reals finite in float64 but not in float32, ``--out ""``, and
``--json`` that would print NaN. Each exits 2 with one line, before any JAX work."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp import validation as val
from jaxtp.cli.common import json_text
from jaxtp.config import preset
from jaxtp.validation import ConfigError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def train_main():
    return load_script(ROOT / "scripts" / "train.py").main


@pytest.fixture(scope="module")
def lqr_main():
    return load_script(ROOT / "scripts" / "evaluate_lqr.py").main


@pytest.fixture(autouse=True)
def eight_gigabytes(monkeypatch):
    monkeypatch.setenv("JAXTP_MEMORY_AVAILABLE", "8G")


UNAFFORDABLE = {
    "--memory-size": ("1000000000", "episode memory"),
    "--episode-steps": ("10000000", "policy batch activations"),  # T // w = 333333 rollouts
    "--transition-hidden": ("1000000", "parameters and Adam state"),
    "--transition-batch-size": ("10000000", "transition batch activations"),
    "--seeds": ("1000000", "policy batch activations"),
}


@pytest.mark.parametrize("flag", list(UNAFFORDABLE))
def test_unaffordable_sizes_are_refused_naming_the_biggest_term(train_main, capsys, tmp_path, flag):
    value, term = UNAFFORDABLE[flag]
    out = tmp_path / "r"
    line = assert_exits_2_with_one_line(train_main, ["--preset", "tiny", "--out", str(out), flag, value], capsys)
    assert "this config needs an estimated" in line and "but 8 GB is available ($JAXTP_MEMORY_AVAILABLE)" in line
    assert f"the biggest term is the {term}" in line, line
    assert not out.exists()  # nothing written: a plain rerun with a smaller value is not refused
    assert_exits_2_with_one_line(train_main, ["--preset", "tiny", "--out", str(out), flag, "0"], capsys)


def test_a_million_seeds_are_refused_without_importing_jax(tmp_path):
    """In a fresh interpreter where ``import jax`` fails: the refusal comes before JAX is needed."""
    probe = (
        "import runpy, sys; sys.modules['jax'] = None; sys.argv = sys.argv[1:]; "
        "runpy.run_path(sys.argv[0], run_name='__main__')"
    )
    args = [str(ROOT / "scripts" / "train.py"), "--preset", "tiny", "--seeds", "1000000", "--out", str(tmp_path / "r")]
    res = subprocess.run(
        [sys.executable, "-c", probe, *args],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "JAXTP_MEMORY_AVAILABLE": "8G"},
    )
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "the biggest term is the policy batch activations" in res.stderr
    assert not (tmp_path / "r").exists()


def test_int32_overflow_is_refused(train_main, capsys, tmp_path):
    line = assert_exits_2_with_one_line(
        train_main, ["--preset", "tiny", "--out", str(tmp_path / "r"), "--policy-delay", "10000000000"], capsys
    )
    assert "config field policy_delay must be a non-negative integer, at most 2147483647 (int32" in line
    assert "10000000000" in line


@pytest.mark.parametrize("field", ["rotation-deg", "policy-lr", "kappa", "process-noise"])
def test_reals_infinite_in_float32_are_refused(train_main, capsys, tmp_path, field):
    line = assert_exits_2_with_one_line(
        train_main, ["--preset", "tiny", "--out", str(tmp_path / "r"), f"--{field}", "1e308"], capsys
    )
    assert f"config field {field.replace('-', '_')} must be a finite number" in line and "float32" in line
    assert not (tmp_path / "r").exists()


def test_positive_reals_that_vanish_in_float32_are_refused():
    with pytest.raises(ConfigError, match=r"dt .*1e-50 \(below 1.18e-38, it computes as 0 in float32\)"):
        preset("tiny", dt=1e-50)


def test_evaluate_lqr_gamma_1e308_json_exits_2_without_output(lqr_main, capsys):
    line = assert_exits_2_with_one_line(lqr_main, ["--gamma", "1e308", "--json"], capsys)
    assert "--gamma must be a finite number, in [-360, 360] degrees, got '1e308'" in line


def test_evaluate_gamma_1e308_exits_2(capsys, tmp_path):
    main = load_script(ROOT / "scripts" / "evaluate.py").main
    line = assert_exits_2_with_one_line(main, ["--run", str(tmp_path), "--gamma", "1e308"], capsys)
    assert "--gamma" in line and "1e308" in line


@pytest.mark.parametrize("text", ["1e39", "-1e308", "361", "nan"])
def test_angles_are_checked_in_float32_and_range(text):
    with pytest.raises(ConfigError, match="degrees"):
        val.check_angle_deg("--gamma", text)
    assert val.check_angle_deg("--gamma", "-360") == -360.0


def test_out_empty_is_refused_and_nothing_is_written(train_main, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = assert_exits_2_with_one_line(train_main, ["--preset", "tiny", "--out", ""], capsys)
    assert line == "error: --out must name a folder, got ''"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "make, shown",
    [
        (lambda d: (d / "f").write_text("x") and d / "f", "exists and is not a directory"),
        (lambda d: (d / "f").write_text("x") and d / "f" / "below", "is a file, not a directory"),
        (lambda d: d / ("x" * 300), "longer than 255 bytes"),
    ],
)
def test_out_errors_name_the_flag(make, shown, tmp_path):
    with pytest.raises(ConfigError, match="^--out ") as exc:
        val.check_out_dir(make(tmp_path), "--out")
    assert shown in str(exc.value)


def test_unwritable_out_is_refused_naming_the_flag(tmp_path, monkeypatch):
    monkeypatch.setattr(val.os, "access", lambda *a: False)
    with pytest.raises(ConfigError, match=r"^--out .* is not writable"):
        val.check_out_dir(tmp_path / "new", "--out")


def test_json_never_prints_nan_or_infinity():
    assert json.loads(json_text({"J": 0.5, "per": [1.0, 2.0]})) == {"J": 0.5, "per": [1.0, 2.0]}
    with pytest.raises(ConfigError, match=r"stationary.J_per_target\[1\] is nan"):
        json_text({"stationary": {"J_per_target": [0.1, float("nan")]}})
    with pytest.raises(ConfigError, match="J is inf"):
        json_text({"J": float("inf")})


@pytest.mark.parametrize(
    "name, value, ok",
    [
        ("--seed", 2**32 - 1, True),
        ("--seed", 2**32, False),  # PRNGKey(2**32) is PRNGKey(0)
        ("--seed", -1, False),
        ("--seed", True, False),
    ],
)
def test_seeds_fit_32_bit_keys(name, value, ok):
    if ok:
        assert val.check_seed(name, value) == value
    else:
        with pytest.raises(ConfigError, match="2\\*\\*32"):
            val.check_seed(name, value)
    with pytest.raises(ConfigError, match="beyond 2\\*\\*32 - 1"):
        val.check_seed("config field seed", 2**32 - 2, count=3)


def test_matrix_and_lists():
    m = val.parse_matrix2x2("--action-map", "1, 0, 0, 1")
    assert m.shape == (2, 2) and m.dtype.name == "float32" and m[0, 0] == 1 and m[0, 1] == 0
    for bad, shown in (("1,0,0", "4 comma-separated"), ("1,0,0,1e39", "float32"), ("1,0,0,x", "number")):
        with pytest.raises(ConfigError, match=shown):
            val.parse_matrix2x2("--action-map", bad)
    with pytest.raises(ConfigError, match="at most 2 items|1 to 2 items"):
        val.parse_float_list("--gammas", "1,2,3", 2, val.check_angle_deg)


@pytest.mark.parametrize(
    "args, shown",
    [
        (["--rl-dir", ""], "--rl-dir must name a folder"),  # Path("") was "." and accepted
        (["--gamma-step", "90"], "--gamma-step"),  # the claims' ±60° / ±120° were off its grid: a KeyError
        (["--gamma-step", "45"], "--gamma-step"),
    ],
)
def test_reproduce_refuses_an_empty_rl_dir_and_a_grid_without_60_and_120(capsys, tmp_path, args, shown):
    """Found by the fuzz test (``make fuzz``): both used to train first and then fail with exit 1."""
    main = load_script(ROOT / "scripts" / "reproduce.py").main
    out = tmp_path / "out"
    line = assert_exits_2_with_one_line(main, ["--preset", "tiny", "--out", str(out), *args], capsys)
    assert shown in line and not out.exists()
