"""Crash-safe checkpoints of a whole training state.

Layout: ``<run>/checkpoints/ckpt_<iteration:06d>/`` holding ``state.msgpack`` (the state as
Flax msgpack) and ``manifest.json`` (iteration, byte size and SHA-256 of the state, the metrics
so far). A checkpoint is written into a temporary directory and renamed into place, so a crash
leaves either the old set or the new one; a truncated or bit-flipped one fails its checksum and
``restore_latest`` falls back to the previous one with a warning.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import Any

from flax import serialization

STATE_FILE = "state.msgpack"
MANIFEST_FILE = "manifest.json"
PREFIX = "ckpt_"


class CheckpointError(ValueError):
    """No usable checkpoint, or one that does not match the run."""


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save(ckpt_dir: Path, iteration: int, state: Any, metrics: list[dict], keep: int = 3) -> Path:
    """Write the checkpoint of ``iteration`` atomically and keep only the newest ``keep``."""
    ckpt_dir = Path(ckpt_dir)
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    blob = serialization.to_bytes(state)
    manifest = {
        "iteration": int(iteration),
        "bytes": len(blob),
        "sha256": hashlib.sha256(blob).hexdigest(),
        "metrics": metrics,
    }
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=ckpt_dir))
    try:
        for name, data in ((STATE_FILE, blob), (MANIFEST_FILE, json.dumps(manifest).encode())):
            with open(tmp / name, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        final = ckpt_dir / f"{PREFIX}{iteration:06d}"
        if final.exists():
            shutil.rmtree(final)
        os.rename(tmp, final)
        _fsync_dir(ckpt_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for old in list_checkpoints(ckpt_dir)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def list_checkpoints(ckpt_dir: Path) -> list[Path]:
    """Checkpoint directories, oldest first (temporary ones excluded)."""
    ckpt_dir = Path(ckpt_dir)
    if not ckpt_dir.is_dir():
        return []
    return sorted(p for p in ckpt_dir.iterdir() if p.is_dir() and p.name.startswith(PREFIX))


def verify(path: Path) -> dict:
    """The manifest of a checkpoint whose state matches its size and checksum, else raise."""
    try:
        manifest = json.loads((path / MANIFEST_FILE).read_text())
        blob = (path / STATE_FILE).read_bytes()
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} is unreadable: {exc}") from None
    if len(blob) != manifest.get("bytes") or hashlib.sha256(blob).hexdigest() != manifest.get("sha256"):
        raise CheckpointError(f"checkpoint {path} is damaged (size or checksum mismatch)")
    return manifest


def restore(path: Path, template: Any) -> tuple[Any, dict]:
    """``(state, manifest)`` of one verified checkpoint, shaped like ``template``."""
    manifest = verify(path)
    try:
        state = serialization.from_bytes(template, (path / STATE_FILE).read_bytes())
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path} does not match this run's config: {exc}") from None
    return state, manifest


def restore_latest(ckpt_dir: Path, template: Any) -> tuple[Any, dict, Path]:
    """The newest valid checkpoint; damaged newer ones are skipped with a warning."""
    candidates = list_checkpoints(ckpt_dir)
    if not candidates:
        raise CheckpointError(f"no checkpoint in {ckpt_dir}")
    for path in reversed(candidates):
        try:
            state, manifest = restore(path, template)
            return state, manifest, path
        except CheckpointError as exc:
            warnings.warn(f"{exc}; falling back to an older checkpoint", stacklevel=2)
    raise CheckpointError(f"every checkpoint in {ckpt_dir} is damaged")
