"""Resuming a run (README, "Resume"): ``--iterations`` (and ``--max-bad-updates``) may change;
any other flag that would change a saved value (``--preset``, ``--window50``, ``--seeds``, a
config field) is refused naming the saved value, and a flag repeating the saved value is
accepted. ``config.json`` and ``final.json`` agree after an extension; a signal during the last
iteration finishes the run."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp.cli.common import run_main
from jaxtp.config import preset
from jaxtp.run.files import resume_command, save_config, writing
from jaxtp.run.runner import TrainingStopped, run_training

ROOT = Path(__file__).resolve().parents[1]
E2E_CFG = preset("tiny", iterations=3)  # as in tests/test_checkpoint.py: one compile per session


@pytest.fixture(scope="module")
def train_main():
    return load_script(ROOT / "scripts" / "train.py").main


def saved(tmp_path, cfg=None, seeds=1, preset_name: str | None = "tiny") -> Path:
    run = tmp_path / "run"
    run.mkdir()
    save_config(run, cfg or preset("tiny"), seeds, preset_name)
    return run


def refused(train_main, capsys, run, *flags) -> str:
    return assert_exits_2_with_one_line(train_main, ["--out", str(run), "--resume", *flags], capsys)


def accepted(train_main, capsys, run, *flags) -> dict:
    """A resume the rules accept, seen through ``--dry-run --json`` (nothing is trained)."""
    with pytest.raises(SystemExit) as exc:
        run_main(train_main, ["--out", str(run), "--resume", "--dry-run", "--json", *flags])
    captured = capsys.readouterr()
    assert exc.value.code == 0, captured.err
    return json.loads(captured.out)


def test_another_preset_is_refused_naming_the_saved_one(train_main, capsys, tmp_path):
    line = refused(train_main, capsys, saved(tmp_path), "--preset", "quick")
    assert line == "error: cannot resume: --preset quick here but the saved run is --preset tiny"


def test_another_preset_on_a_run_that_does_not_record_it_names_the_field(train_main, capsys, tmp_path):
    line = refused(train_main, capsys, saved(tmp_path, preset_name=None), "--preset", "quick")
    assert "cannot resume: --preset quick: config field memory_size is 1500 here but 60 in the saved run" in line


def test_window50_is_refused_naming_the_saved_window(train_main, capsys, tmp_path):
    line = refused(train_main, capsys, saved(tmp_path), "--window50")
    assert "cannot resume: --window50: config field transition_window is 50 here but 0 in the saved run" in line


def test_explicit_seeds_that_differ_are_refused(train_main, capsys, tmp_path):
    line = refused(train_main, capsys, saved(tmp_path, seeds=3), "--seeds", "1")
    assert line == "error: cannot resume: --seeds 1 here but 3 in the saved run"


def test_a_changed_config_field_is_refused(train_main, capsys, tmp_path):
    line = refused(train_main, capsys, saved(tmp_path), "--policy-lr", "0.01")
    assert "config field policy_lr is 0.01 here but 0.003 in the saved run" in line
    assert "(a resume may change only iterations, max_bad_updates)" in line


def test_flags_that_repeat_the_saved_values_are_accepted(train_main, capsys, tmp_path):
    run = saved(tmp_path, cfg=preset("tiny", transition_window=50, policy_rollouts=1), seeds=3)
    est = accepted(train_main, capsys, run, "--preset", "tiny", "--window50", "--seeds", "3", "--policy-lr", "0.003")
    assert est["seeds"] == 3 and est["iterations"] == 6
    assert accepted(train_main, capsys, run, "--iterations", "9")["iterations"] == 9


def test_resume_hint_and_write_errors_quote_the_path():
    run = Path("/tmp/a run/with 'quotes'")
    assert resume_command(run) == "python scripts/train.py --out '/tmp/a run/with '\"'\"'quotes'\"'\"'' --resume"
    with pytest.raises(OSError) as exc, writing("metrics.csv", run):
        raise OSError(28, "No space left on device")
    assert resume_command(run) in str(exc.value)


def signal_at(iteration: int):
    """A progress callback that sends this process SIGTERM once ``iteration`` is written, so the
    signal lands while the next iteration runs."""

    def progress(done: int, metrics: dict) -> None:
        if done == iteration:
            os.kill(os.getpid(), signal.SIGTERM)

    return progress


def test_sigterm_in_the_last_iteration_finishes_and_iterations_extend_consistently(train_main, capsys, tmp_path):
    run = tmp_path / "run"
    with pytest.raises(TrainingStopped) as exc:  # a signal during iteration 2 of 3: stop after it
        run_training(E2E_CFG, run, progress_fn=signal_at(1))
    assert exc.value.exit_code == 128 + signal.SIGTERM and not (run / "final.json").exists()
    final = run_training(E2E_CFG, run, resume=True, progress_fn=signal_at(2))  # during iteration 3 of 3
    assert final["iterations"] == 3
    assert json.loads((run / "final.json").read_text()) == final

    with pytest.raises(SystemExit) as done:  # extend to 4 iterations: config.json follows
        run_main(train_main, ["--out", str(run), "--resume", "--iterations", "4", "--no-progress", "--json"])
    assert done.value.code == 0
    printed = json.loads(capsys.readouterr().out)
    config = json.loads((run / "config.json").read_text())
    assert printed["iterations"] == config["config"]["iterations"] == 4
    assert json.loads((run / "final.json").read_text()) == printed

    line = refused(train_main, capsys, run, "--iterations", "2")
    assert "cannot resume: --iterations 2 is below the 4 iterations already done" in line
    assert json.loads((run / "config.json").read_text())["config"]["iterations"] == 4  # untouched
    assert json.loads((run / "final.json").read_text())["iterations"] == 4
