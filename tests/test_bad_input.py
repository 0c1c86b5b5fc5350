"""Every way a user can go wrong with scripts/train.py ends in status 2 and one line naming the
problem (``--debug``: the traceback too): config values, flag combinations, paths, resuming
with another config (the field is named), a full disk or an unwritable directory."""

from __future__ import annotations

import csv
import errno
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp.cli.common import run_main
from jaxtp.config import preset
from jaxtp.run import checkpoint as ckpt
from jaxtp.run import files as run_files
from jaxtp.run.files import save_config

ROOT = Path(__file__).resolve().parents[1]
TINY = preset("tiny")
E2E_CFG = preset("tiny", iterations=3)  # as in tests/test_checkpoint.py: one compile per session


@pytest.fixture(scope="module")
def train_main():
    mod = load_script(ROOT / "scripts" / "train.py")
    return mod.main


@pytest.fixture
def saved_run(tmp_path):
    """A run directory as a tiny run leaves it before its first checkpoint."""
    run = tmp_path / "saved"
    run.mkdir()
    save_config(run, TINY, 1)
    return run


def fails(train_main, capsys, argv) -> str:
    """Run the script in-process; assert status 2 and a single line; return that line."""
    return assert_exits_2_with_one_line(train_main, argv, capsys)


CASES = {
    "unknown preset": (["--preset", "nope"], "unknown preset 'nope'"),
    "zero hidden": (["--transition-hidden", "0"], "config field transition_hidden must be a positive integer, got 0"),
    "nan learning rate": (["--policy-lr", "nan"], "config field policy_lr must be a finite number, positive"),
    "warmup too long": (["--warmup-steps", "190"], "warmup_steps + unroll_steps must be <= episode_steps"),
    "bad choice": (["--targets", "sideways"], "argument --targets: invalid choice"),
    "not a number": (["--iterations", "ten"], "argument --iterations: invalid int value"),
    "unknown flag": (["--no-such-flag"], "unrecognized arguments: --no-such-flag"),
    "zero seeds": (["--seeds", "0"], "--seeds must be an integer of at least 1, got 0"),
    "zero keep": (["--keep", "0"], "--keep must be an integer of at least 1, got 0"),
    "zero checkpoint interval": (["--checkpoint-every", "0"], "--checkpoint-every must be an integer of at least"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_values_and_flags(train_main, capsys, tmp_path, name):
    argv, message = CASES[name]
    line = fails(train_main, capsys, ["--preset", "tiny", "--out", str(tmp_path / "r"), "--no-progress", *argv])
    assert message in line
    assert not (tmp_path / "r" / "config.json").exists()


def test_resume_of_a_missing_directory(train_main, capsys, tmp_path):
    missing = tmp_path / "missing"
    assert f"run directory {missing} does not exist" in fails(train_main, capsys, ["--out", str(missing), "--resume"])
    assert not missing.exists()


def test_resume_of_a_directory_that_is_not_a_run(train_main, capsys, tmp_path):
    line = fails(train_main, capsys, ["--out", str(tmp_path), "--resume"])
    assert f"{tmp_path} is not a training run (no config.json)" in line


def test_resume_with_a_broken_config_json(train_main, capsys, saved_run):
    (saved_run / "config.json").write_text('{"config": {"transition_hiden": 3}, "seeds": 1}')
    assert "config.json is not a valid run config" in fails(train_main, capsys, ["--out", str(saved_run), "--resume"])


def test_out_is_a_file(train_main, capsys, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    assert f"--out {f} exists and is not a directory" in fails(
        train_main, capsys, ["--preset", "tiny", "--out", str(f)]
    )


def test_existing_run_without_resume(train_main, capsys, saved_run):
    line = fails(train_main, capsys, ["--preset", "tiny", "--out", str(saved_run)])
    assert "already holds a run; pass --resume" in line


def test_resume_with_another_transition_hidden_names_the_field(train_main, capsys, saved_run):
    line = fails(train_main, capsys, ["--out", str(saved_run), "--resume", "--transition-hidden", "64"])
    assert "cannot resume: config field transition_hidden is 64 here but 32 in the saved run" in line


def test_resume_with_other_seeds(train_main, capsys, saved_run):
    line = fails(train_main, capsys, ["--out", str(saved_run), "--resume", "--seeds", "2"])
    assert "cannot resume: --seeds 2 here but 1" in line


def test_checkpoint_written_by_another_config_names_the_field(train_main, capsys, saved_run):
    other = preset("tiny", transition_hidden=16)
    ckpt.save(
        saved_run / "checkpoints", 1, {"x": np.zeros(1, np.float32)}, [], info={"config": other.to_dict(), "seeds": 1}
    )
    line = fails(train_main, capsys, ["--out", str(saved_run), "--resume"])
    assert "cannot resume: config field transition_hidden is 32 here but 16 in checkpoint iteration 1" in line


def test_checkpoint_of_another_shape_is_refused(train_main, capsys, saved_run):
    ckpt.save(saved_run / "checkpoints", 1, {"x": np.zeros(1, np.float32)}, [])  # no config recorded
    line = fails(train_main, capsys, ["--out", str(saved_run), "--resume"])
    assert "cannot resume: checkpoint" in line and "does not match this run's config" in line


def test_malformed_fault_switch(train_main, capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("JAXTP_FAULT", "nan_everything:1")
    line = fails(train_main, capsys, ["--preset", "tiny", "--out", str(tmp_path / "r")])
    assert "JAXTP_FAULT: unknown fault 'nan_everything'" in line


def test_unwritable_output_directory(train_main, capsys, tmp_path, monkeypatch):
    def refuse(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr("tempfile.mkstemp", refuse)  # (chmod does not stop root)
    line = fails(train_main, capsys, ["--preset", "tiny", "--out", str(tmp_path / "r")])
    assert f"--out {tmp_path / 'r'} is not writable: Permission denied" in line


def test_full_disk_when_writing_the_config(train_main, capsys, tmp_path, monkeypatch):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(run_files, "atomic_write_text", full)
    line = fails(train_main, capsys, ["--preset", "tiny", "--out", str(tmp_path / "r")])
    assert "cannot write config.json and metrics.csv" in line and "No space left on device" in line
    assert "--resume" in line


def test_debug_shows_the_traceback(train_main, capsys):
    with pytest.raises(SystemExit) as exc:
        run_main(train_main, ["--preset", "tiny", "--transition-hidden", "0", "--debug"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err
    assert err.strip().splitlines()[-1] == "error: config field transition_hidden must be a positive integer, got 0"


def test_script_status_and_single_line_in_a_subprocess(tmp_path):
    res = subprocess.run(
        [sys.executable, "scripts/train.py", "--preset", "tiny", "--out", str(tmp_path / "r"), "--transition-lr", "-1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2
    expected = "error: config field transition_lr must be a finite number, positive, got -1.0"
    assert res.stderr.strip().splitlines() == [expected]


@pytest.mark.slow
def test_full_disk_during_a_checkpoint_stops_cleanly(train_main, capsys, tmp_path, monkeypatch):
    """The second checkpoint hits ENOSPC (injected through the runner's ``before_publish`` hook):
    status 2, one error line after the fault warning, the first checkpoint intact, and the run
    resumes from it once there is room again."""
    run = tmp_path / "r"
    monkeypatch.setenv("JAXTP_FAULT", "enospc_checkpoint:2")
    argv = ["--preset", "tiny", "--iterations", str(E2E_CFG.iterations), "--out", str(run), "--no-progress"]
    with pytest.raises(SystemExit) as exc:
        run_main(train_main, argv)
    assert exc.value.code == 2
    warning, line = capsys.readouterr().err.strip().splitlines()
    assert warning == "warning: JAXTP_FAULT=enospc_checkpoint:2 injects test faults"
    assert line.startswith("error: cannot write the checkpoint of iteration 2 in")
    assert "No space left on device" in line and f"resume with: python scripts/train.py --out {run} --resume" in line
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["ckpt_000001"]
    ckpt.verify(run / "checkpoints" / "ckpt_000001")
    with open(run / "metrics.csv") as f:
        assert [r["iteration"] for r in csv.DictReader(f)] == ["1"]
    assert not (run / ".lock").exists()

    monkeypatch.delenv("JAXTP_FAULT")
    with pytest.raises(SystemExit) as exc:
        run_main(train_main, ["--out", str(run), "--resume", "--no-progress"])
    assert exc.value.code == 0
    assert "ckpt_000001 (iteration 1)" in capsys.readouterr().err
    assert [p.name for p in ckpt.list_checkpoints(run / "checkpoints")][-1] == "ckpt_000003"
