"""Crash-safe checkpoints: atomic writes, rotation, checksums, fallback past damaged ones,
refusal of checkpoints from another config, and (end to end) a resume after a damaged newest
checkpoint that trims metrics.csv and then finishes exactly like the uninterrupted run."""

from __future__ import annotations

import csv
import errno
import json
import logging
import warnings

import jax
import numpy as np
import pytest

from jaxtp.config import preset
from jaxtp.run import checkpoint as ckpt
from jaxtp.run.runner import run_training


def tiny_state(i: int, hidden: int = 3) -> dict:
    """A small stand-in for a TrainState: nested params, an int counter, a PRNG key."""
    return {
        "params": {"w": np.full((2, hidden), float(i), np.float32), "b": np.arange(hidden, dtype=np.float32) + i},
        "opt": {"count": np.asarray(i, np.int32)},
        "key": np.asarray(jax.random.PRNGKey(i)),
        "iteration": np.asarray(i, np.int32),
    }


def rows_upto(i: int) -> list[dict]:
    return [{"iteration": k, "seed": 0, "loss": 1.0 / k, "nan_metric": float("nan")} for k in range(1, i + 1)]


def save_series(d, n: int, keep: int = 10):
    for i in range(1, n + 1):
        ckpt.save(d, i, tiny_state(i), rows_upto(i), keep=keep, info={"config": {"seed": 0}, "seeds": 1})


def assert_state_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_roundtrip_keeps_everything(tmp_path):
    path = ckpt.save(tmp_path, 7, tiny_state(7), rows_upto(7), info={"seeds": 1})
    assert path.name == "ckpt_000007"
    state, manifest = ckpt.restore(path, tiny_state(0))
    assert_state_equal(state, tiny_state(7))
    assert manifest["iteration"] == 7 and manifest["info"] == {"seeds": 1}
    assert [r["loss"] for r in manifest["metrics"]] == [r["loss"] for r in rows_upto(7)]
    assert np.isnan(manifest["metrics"][-1]["nan_metric"])


def test_only_the_newest_are_kept(tmp_path):
    for i in range(1, 6):
        ckpt.save(tmp_path, i, tiny_state(i), rows_upto(i), keep=2)
    assert [p.name for p in ckpt.list_checkpoints(tmp_path)] == ["ckpt_000004", "ckpt_000005"]


def _truncate(p):
    f = p / ckpt.STATE_FILE
    f.write_bytes(f.read_bytes()[: len(f.read_bytes()) // 2])


def _flip_state_bit(p):
    f = p / ckpt.STATE_FILE
    b = bytearray(f.read_bytes())
    b[len(b) // 2] ^= 0x01
    f.write_bytes(bytes(b))


def _flip_manifest_metric(p):  # still valid JSON, but not what was written
    f = p / ckpt.MANIFEST_FILE
    m = json.loads(f.read_text())
    m["metrics"][0]["loss"] = 2.0
    f.write_text(json.dumps(m))


def _garble_manifest(p):
    (p / ckpt.MANIFEST_FILE).write_text('{"iteration": 3, "by')


def _drop_state(p):
    (p / ckpt.STATE_FILE).unlink()


@pytest.mark.parametrize("damage", [_truncate, _flip_state_bit, _flip_manifest_metric, _garble_manifest, _drop_state])
def test_damaged_newest_falls_back_to_previous(tmp_path, damage):
    save_series(tmp_path, 3)
    damage(tmp_path / "ckpt_000003")
    with pytest.raises(ckpt.CheckpointError, match="ckpt_000003"):
        ckpt.verify(tmp_path / "ckpt_000003")
    with pytest.warns(ckpt.CheckpointWarning, match="ckpt_000003.*falling back"):
        state, manifest, path = ckpt.restore_latest(tmp_path, tiny_state(0))
    assert path.name == "ckpt_000002" and manifest["iteration"] == 2
    assert_state_equal(state, tiny_state(2))
    assert len(manifest["metrics"]) == 2


def test_every_checkpoint_damaged_is_an_error(tmp_path):
    save_series(tmp_path, 2)
    for p in ckpt.list_checkpoints(tmp_path):
        _flip_state_bit(p)
    with pytest.warns(ckpt.CheckpointWarning), pytest.raises(ckpt.CheckpointError, match="every checkpoint"):
        ckpt.restore_latest(tmp_path, tiny_state(0))
    with pytest.raises(ckpt.CheckpointError, match="no checkpoint"):
        ckpt.restore_latest(tmp_path / "nothing", tiny_state(0))


@pytest.mark.parametrize("fail_on", ["state", "manifest", "before_publish", "rename"])
def test_failed_write_leaves_older_checkpoints_intact(tmp_path, monkeypatch, fail_on):
    save_series(tmp_path, 2)
    real_write, real_rename = ckpt._write_file, ckpt.os.rename

    def write(path, data):
        if path.name == {"state": ckpt.STATE_FILE, "manifest": ckpt.MANIFEST_FILE}.get(fail_on):
            real_write(path, data[:10])  # a partial write, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")
        real_write(path, data)

    def rename(src, dst):
        if fail_on == "rename":
            raise OSError(errno.EROFS, "Read-only file system")
        real_rename(src, dst)

    def before_publish(iteration):  # the runner's fault hook: the files are written, not yet renamed
        assert iteration == 3 and any(p.name.startswith(".tmp-ckpt_000003") for p in tmp_path.iterdir())
        if fail_on == "before_publish":
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(ckpt, "_write_file", write)
    monkeypatch.setattr(ckpt.os, "rename", rename)
    with pytest.raises(OSError):
        ckpt.save(tmp_path, 3, tiny_state(3), rows_upto(3), keep=1, before_publish=before_publish)
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt_000001", "ckpt_000002"]  # no scraps, none rotated
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing damaged to skip
        _, manifest, path = ckpt.restore_latest(tmp_path, tiny_state(0))
    assert path.name == "ckpt_000002"


def test_scraps_of_a_killed_writer_are_ignored_then_removed(tmp_path):
    save_series(tmp_path, 2)
    scrap = tmp_path / ".tmp-ckpt_000003-999-1"
    scrap.mkdir()
    (scrap / ckpt.STATE_FILE).write_bytes(b"half a sta")
    assert [p.name for p in ckpt.list_checkpoints(tmp_path)] == ["ckpt_000001", "ckpt_000002"]
    _, manifest, _ = ckpt.restore_latest(tmp_path, tiny_state(0))
    assert manifest["iteration"] == 2
    ckpt.save(tmp_path, 3, tiny_state(3), rows_upto(3))
    assert not scrap.exists()


def test_resaving_an_iteration_replaces_it(tmp_path):
    save_series(tmp_path, 2)
    _flip_state_bit(tmp_path / "ckpt_000002")
    ckpt.save(tmp_path, 2, tiny_state(2), rows_upto(2))
    ckpt.verify(tmp_path / "ckpt_000002")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt_000001", "ckpt_000002"]


def test_checkpoint_of_another_shape_is_a_mismatch_not_damage(tmp_path):
    save_series(tmp_path, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # must not be "fallen back" from
        shape = r"\['params'\]\['b'\] has shape \(3,\) float32 there but \(5,\) float32 here"
        with pytest.raises(ckpt.CheckpointMismatch, match=shape):
            ckpt.restore_latest(tmp_path, tiny_state(0, hidden=5))
        with pytest.raises(ckpt.CheckpointMismatch):
            ckpt.restore_latest(tmp_path, {"other": np.zeros(3, np.float32)})


def test_check_callback_sees_the_manifest_and_can_refuse(tmp_path):
    save_series(tmp_path, 2)
    seen = []

    def check(manifest):
        seen.append(manifest["iteration"])
        raise ValueError("refused")

    with pytest.raises(ValueError, match="refused"):
        ckpt.restore_latest(tmp_path, tiny_state(0), check=check)
    assert seen == [2]


# --- end to end through run_training (in-process; compiles the tiny iteration once) ---------

E2E_CFG = preset("tiny", iterations=3)  # shared with tests/test_bad_input.py (one compile)


def _csv_rows(path):
    with open(path) as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


@pytest.mark.slow
def test_resume_after_damaged_newest_checkpoint(tmp_path, caplog):
    run = tmp_path / "run"
    first = run_training(E2E_CFG, run)
    full_rows = _csv_rows(run / "metrics.csv")
    assert [r["iteration"] for r in full_rows] == ["1", "2", "3"]
    final_sha = ckpt.verify(run / "checkpoints" / "ckpt_000003")["sha256"]
    manifest = ckpt.verify(run / "checkpoints" / "ckpt_000003")
    assert manifest["info"]["config"] == E2E_CFG.to_dict() and manifest["info"]["seeds"] == 1

    _flip_state_bit(run / "checkpoints" / "ckpt_000003")
    with caplog.at_level(logging.INFO, logger="jaxtp"):
        run_training(E2E_CFG, run, resume=True, stop_after=2)  # restore only, train nothing
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any(m.startswith("checkpoint") and "ckpt_000003 is damaged" in m for m in warned), warned
    said = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert any(m.startswith("resuming from") and "ckpt_000002 (iteration 2)" in m for m in said), said
    assert _csv_rows(run / "metrics.csv") == full_rows[:2]  # rows beyond the checkpoint dropped
    assert (run / "checkpoints" / ".damaged-ckpt_000003").is_dir()

    again = run_training(E2E_CFG, run, resume=True)
    assert _csv_rows(run / "metrics.csv") == full_rows
    assert ckpt.verify(run / "checkpoints" / "ckpt_000003")["sha256"] == final_sha
    assert {k: v for k, v in again.items() if k != "wall_s"} == {k: v for k, v in first.items() if k != "wall_s"}
