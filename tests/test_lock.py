"""One writer per run directory: a live writer makes a second one refuse (exit 2 from the
script); a lock left by a killed or finished process is recognised as stale and taken over."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp.config import preset
from jaxtp.run.files import save_config
from jaxtp.run.lock import LOCK_FILE, RunLock
from jaxtp.run.runner import run_training
from jaxtp.validation import ConfigError

ROOT = Path(__file__).resolve().parents[1]
HOLDER = (
    "import sys, time; from jaxtp.run.lock import RunLock\n"
    "with RunLock(sys.argv[1]):\n"
    "    print('locked', flush=True); time.sleep(120)\n"
)


def _train_main():
    mod = load_script(ROOT / "scripts" / "train.py")
    return mod.main


@pytest.fixture
def holder(tmp_path):
    """A separate process holding the lock of ``tmp_path / 'run'``: ``(run_dir, Popen)``."""
    run = tmp_path / "run"
    run.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(run)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "locked"
        yield run, proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


def test_second_lock_in_process_refuses_then_is_released(tmp_path):
    with RunLock(tmp_path):
        assert (tmp_path / LOCK_FILE).read_text() == str(os.getpid())
        with pytest.raises(ConfigError, match=f"in use by process {os.getpid()}"):
            RunLock(tmp_path).__enter__()
    assert not (tmp_path / LOCK_FILE).exists()
    with RunLock(tmp_path):  # free again
        pass


def test_live_writer_in_another_process_refuses(holder):
    run, proc = holder
    with pytest.raises(ConfigError, match=f"in use by process {proc.pid}"):
        with RunLock(run):
            pass
    # run_training refuses before it builds or compiles anything
    with pytest.raises(ConfigError, match=f"in use by process {proc.pid}"):
        run_training(preset("tiny"), run)
    assert not (run / "config.json").exists()


def test_script_refuses_second_writer_with_status_2(holder):
    run, proc = holder
    save_config(run, preset("tiny"), 1)
    res = subprocess.run(
        [sys.executable, "scripts/train.py", "--out", str(run), "--resume", "--no-progress"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and f"in use by process {proc.pid}" in lines[0], lines


def test_lock_of_a_sigkilled_writer_is_taken_over(holder):
    run, proc = holder
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (run / LOCK_FILE).read_text() == str(proc.pid)  # left behind by the killed process
    with RunLock(run):
        assert (run / LOCK_FILE).read_text() == str(os.getpid())


def test_stale_lock_with_a_dead_pid_is_taken_over(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # its pid now names no process
    (tmp_path / LOCK_FILE).write_text(str(dead.pid))
    with RunLock(tmp_path):
        assert (tmp_path / LOCK_FILE).read_text() == str(os.getpid())
    assert not (tmp_path / LOCK_FILE).exists()


def test_unlocked_lock_file_with_a_reused_live_pid_is_taken_over(tmp_path):
    # The pid in the file lives (pid reuse), but no process holds the lock: stale.
    (tmp_path / LOCK_FILE).write_text(str(os.getppid()))
    with RunLock(tmp_path):
        assert (tmp_path / LOCK_FILE).read_text() == str(os.getpid())


def test_script_second_writer_message_in_process(holder, capsys):
    run, proc = holder
    assert_exits_2_with_one_line(
        _train_main(),
        ["--preset", "tiny", "--out", str(run), "--no-progress"],
        capsys,
        f"run directory {run} is in use by process {proc.pid}",
    )
