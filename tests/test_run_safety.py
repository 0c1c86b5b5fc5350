"""A run never touches files outside its directory (symbolic links inside it are refused or not
followed, nothing is deleted through them); evaluate.py reports a damaged checkpoint in one
warning line; an unwritable ``--out`` is found before the evaluation, so no ``--json`` result
is lost."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp import validation
from jaxtp.cli import eval as eval_cli
from jaxtp.cli.common import run_main
from jaxtp.config import preset
from jaxtp.run import checkpoint as ckpt
from jaxtp.run.files import atomic_write_text, save_config
from jaxtp.run.lock import RunLock
from jaxtp.run.safe_paths import remove_tree
from jaxtp.train import initial_state
from jaxtp.validation import ConfigError

ROOT = Path(__file__).resolve().parents[1]
STATE = {"x": np.arange(3, dtype=np.float32)}


@pytest.fixture
def outside(tmp_path) -> Path:
    """A folder outside the run, with a file that must survive."""
    d = tmp_path / "outside"
    d.mkdir()
    (d / "precious.txt").write_text("keep me")
    return d


def test_a_linked_checkpoints_folder_is_refused(tmp_path, outside):
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoints").symlink_to(outside)
    with pytest.raises(ckpt.CheckpointError, match="is a symbolic link"):
        ckpt.save(run / "checkpoints", 1, STATE, [])
    with pytest.raises(ckpt.CheckpointError, match="symbolic link"):
        ckpt.list_checkpoints(run / "checkpoints")
    assert sorted(p.name for p in outside.iterdir()) == ["precious.txt"]


def test_train_resume_refuses_a_linked_checkpoints_folder(tmp_path, outside, capsys):
    run = tmp_path / "run"
    run.mkdir()
    save_config(run, preset("tiny"), 1, "tiny")
    (run / "checkpoints").symlink_to(outside)
    main = load_script(ROOT / "scripts" / "train.py").main
    line = assert_exits_2_with_one_line(main, ["--out", str(run), "--resume", "--no-progress"], capsys)
    assert "checkpoint folder" in line and "is a symbolic link" in line
    assert sorted(p.name for p in outside.iterdir()) == ["precious.txt"]


def test_linked_checkpoints_are_not_followed_nor_deleted_through(tmp_path, outside):
    ckpts = tmp_path / "run" / "checkpoints"
    ckpt.save(ckpts, 1, STATE, [])
    (ckpts / "ckpt_000000").symlink_to(outside)  # older than every real one: first to be pruned
    (ckpts / ".tmp-ckpt_000009-1-1").symlink_to(outside)  # looks like a killed writer's scraps
    assert [p.name for p in ckpt.list_checkpoints(ckpts)] == ["ckpt_000001"]
    for i in (2, 3):
        ckpt.save(ckpts, i, STATE, [], keep=1)
    assert [p.name for p in ckpt.list_checkpoints(ckpts)] == ["ckpt_000003"]
    assert (outside / "precious.txt").read_text() == "keep me"


def test_a_checkpoint_whose_files_are_links_counts_as_damaged(tmp_path, outside):
    ckpts = tmp_path / "run" / "checkpoints"
    ckpt.save(ckpts, 1, STATE, [])
    newest = ckpt.save(ckpts, 2, STATE, [])
    (outside / "state.msgpack").write_bytes((newest / "state.msgpack").read_bytes())
    (newest / "state.msgpack").unlink()
    (newest / "state.msgpack").symlink_to(outside / "state.msgpack")
    with pytest.raises(ckpt.CheckpointError, match="symbolic link"):
        ckpt.verify(newest)
    with pytest.warns(ckpt.CheckpointWarning, match="symbolic link"):
        _, manifest, path = ckpt.restore_latest(ckpts, STATE)
    assert path.name == "ckpt_000001" and manifest["iteration"] == 1


def test_run_files_replace_links_instead_of_writing_through_them(tmp_path, outside):
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.csv").symlink_to(outside / "precious.txt")
    (run / ".final.json.tmp").symlink_to(outside / "precious.txt")  # a planted temporary file
    atomic_write_text(run / "metrics.csv", "iteration,seed\n")
    atomic_write_text(run / "final.json", "{}")
    assert not (run / "metrics.csv").is_symlink() and (run / "metrics.csv").read_text() == "iteration,seed\n"
    assert (outside / "precious.txt").read_text() == "keep me"


def test_a_linked_lock_file_is_refused_and_its_target_untouched(tmp_path, outside):
    run = tmp_path / "run"
    run.mkdir()
    (run / ".lock").symlink_to(outside / "precious.txt")
    with pytest.raises(ConfigError, match="symbolic link"), RunLock(run):
        pass
    assert (outside / "precious.txt").read_text() == "keep me"


def test_remove_tree_removes_a_link_not_its_target(tmp_path, outside):
    link = tmp_path / "link"
    link.symlink_to(outside)
    remove_tree(link)
    assert not os.path.lexists(link) and (outside / "precious.txt").read_text() == "keep me"


@pytest.fixture(scope="module")
def two_checkpoint_run(tmp_path_factory) -> Path:
    """A tiny run with the iteration-0 state saved as checkpoints 1 and 2 (no training)."""
    run = tmp_path_factory.mktemp("damaged") / "run"
    run.mkdir()
    cfg = preset("tiny")
    save_config(run, cfg, 1, "tiny")
    state = initial_state(cfg, 0)
    for i in (1, 2):
        ckpt.save(run / "checkpoints", i, state, [], info={"config": cfg.to_dict(), "seeds": 1})
    return run


def test_evaluate_warns_in_one_line_about_a_damaged_checkpoint(two_checkpoint_run, capsys):
    state_file = two_checkpoint_run / "checkpoints" / "ckpt_000002" / "state.msgpack"
    blob = bytearray(state_file.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    state_file.write_bytes(bytes(blob))
    main = load_script(ROOT / "scripts" / "evaluate.py").main
    with pytest.raises(SystemExit) as exc:
        run_main(main, ["--run", str(two_checkpoint_run), "--json"])
    assert exc.value.code == 0
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("warning: checkpoint ") and "ckpt_000002 is damaged" in lines[0]
    assert "falling back to an older checkpoint" in lines[0]
    assert json.loads(captured.out)["run"] == str(two_checkpoint_run)


def test_an_unwritable_out_is_found_before_the_evaluation(tmp_path, capsys, monkeypatch):
    def refuse(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied")

    def never(*a, **k):
        raise AssertionError("evaluated although --out cannot be written")

    monkeypatch.setattr(validation.tempfile, "mkstemp", refuse)  # (chmod does not stop root)
    monkeypatch.setattr(eval_cli, "evaluate_controller", never)
    main = load_script(ROOT / "scripts" / "evaluate_lqr.py").main
    line = assert_exits_2_with_one_line(main, ["--json", "--out", str(tmp_path / "o")], capsys)
    assert line == f"error: --out {tmp_path / 'o'} is not writable: Permission denied"
