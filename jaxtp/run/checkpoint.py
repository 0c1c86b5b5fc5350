"""Crash-safe checkpoints of a whole training state.

Layout: ``<run>/checkpoints/ckpt_<iteration:06d>/`` holding ``state.msgpack`` (the state as
Flax msgpack: both models' parameters, both optimizer states, the episode memory, the RNG key
and the iteration counter) and ``manifest.json`` (iteration, byte size and SHA-256 of the state,
the metrics so far, the run's config, and a SHA-256 of the manifest itself).

A checkpoint is written into a temporary directory, fsynced and renamed into place, so a crash
at any moment leaves either the old set or the new one (a killed writer's temporary directory
is ignored and removed by the next save). Only the newest ``keep`` are kept, older ones being
deleted only after the new one is in place. A truncated or bit-flipped checkpoint fails its
checksums and ``restore_latest`` falls back to the previous one with a ``CheckpointWarning``;
a valid checkpoint whose arrays do not fit the run (another config) raises ``CheckpointMismatch``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import re
import shutil
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np
from flax import serialization

from jaxtp.run.safe_paths import LinkRefused, check_not_link, read_bytes, remove_tree

STATE_FILE = "state.msgpack"
MANIFEST_FILE = "manifest.json"
PREFIX = "ckpt_"
FORMAT = 1
_NAME = re.compile(rf"^{PREFIX}\d+$")
_SCRATCH = (".tmp-", ".old-")


class CheckpointError(ValueError):
    """No usable checkpoint, or one that does not match the run."""


class CheckpointMismatch(CheckpointError):
    """An intact checkpoint that belongs to another configuration (never fallen back from)."""


class CheckpointWarning(UserWarning):
    """A damaged checkpoint was skipped in favour of an older one."""


@contextlib.contextmanager
def warnings_as_log(logger: logging.Logger):
    """While active, warnings (a damaged checkpoint skipped, ...) become one log line each on
    ``logger`` instead of Python's multi-line warning text."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CheckpointWarning)
        try:
            yield
        finally:
            for w in caught:
                logger.warning("%s", " ".join(str(w.message).split()))


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _manifest_digest(manifest: dict) -> str:
    body = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _write_file(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _remove_scratch(ckpt_dir: Path) -> None:
    """Temporary directories of a writer that was killed mid-save (only one writer: the lock)."""
    for p in ckpt_dir.iterdir():
        if p.name.startswith(_SCRATCH):
            _discard(p)


def _discard(path: Path) -> None:
    """Remove a checkpoint folder (a link: the link only); errors ignored, as for stale ones."""
    try:
        remove_tree(path)
    except OSError:
        pass


def _checkpoint_dir(ckpt_dir: Path) -> Path:
    """``ckpt_dir`` unless it is a symbolic link (``CheckpointError``: never followed)."""
    try:
        return check_not_link(Path(ckpt_dir), "checkpoint folder")
    except LinkRefused as exc:
        raise CheckpointError(str(exc)) from None


def save(
    ckpt_dir: Path,
    iteration: int,
    state: Any,
    metrics: list[dict],
    keep: int = 3,
    info: dict | None = None,
    before_publish: Callable[[int], None] | None = None,
) -> Path:
    """Write the checkpoint of ``iteration`` atomically and keep only the newest ``keep``.

    ``info`` (JSON-able, e.g. the config) is stored in the manifest. ``before_publish(iteration)``
    runs once the files are written and synced, before the rename that publishes them (the
    runner's fault hook; an exception there is a failed write). On any error (a full disk, a
    read-only directory) nothing of the new checkpoint remains and the older ones are intact."""
    if keep < 1:
        raise ValueError(f"keep must be at least 1, got {keep}")
    ckpt_dir = _checkpoint_dir(ckpt_dir)
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    _remove_scratch(ckpt_dir)
    blob = serialization.to_bytes(state)
    manifest = {
        "format": FORMAT,
        "iteration": int(iteration),
        "bytes": len(blob),
        "sha256": hashlib.sha256(blob).hexdigest(),
        "metrics": metrics,
        "info": info or {},
    }
    manifest["manifest_sha256"] = _manifest_digest(manifest)
    final = ckpt_dir / f"{PREFIX}{iteration:06d}"
    tmp = ckpt_dir / f".tmp-{final.name}-{os.getpid()}-{time.time_ns()}"
    os.mkdir(tmp)  # (not mkdtemp: the umask decides the mode, as for any directory)
    old = None
    try:
        _write_file(tmp / STATE_FILE, blob)
        _write_file(tmp / MANIFEST_FILE, json.dumps(manifest).encode())
        _fsync_dir(tmp)
        if before_publish is not None:
            before_publish(iteration)
        if os.path.lexists(final):  # re-saving an iteration (after a fallback): move the old one aside first
            old = ckpt_dir / f".old-{final.name}"
            _discard(old)
            os.rename(final, old)
        os.rename(tmp, final)
        _fsync_dir(ckpt_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not os.path.lexists(final):
            os.rename(old, final)
        raise
    if old is not None:
        _discard(old)
    for stale in list_checkpoints(ckpt_dir)[:-keep]:
        _discard(stale)
    return final


def list_checkpoints(ckpt_dir: Path) -> list[Path]:
    """Checkpoint directories, oldest first (temporary ones and symbolic links excluded: a link
    is never followed). ``CheckpointError`` when ``ckpt_dir`` itself is a link."""
    ckpt_dir = _checkpoint_dir(ckpt_dir)
    if not ckpt_dir.is_dir():
        return []
    return sorted(p for p in ckpt_dir.iterdir() if _NAME.match(p.name) and p.is_dir() and not p.is_symlink())


def _load(path: Path) -> tuple[dict, bytes]:
    path = Path(path)
    try:
        check_not_link(path, "checkpoint")
        manifest = json.loads(read_bytes(path / MANIFEST_FILE, "checkpoint file"))
        blob = read_bytes(path / STATE_FILE, "checkpoint file")
    except (OSError, ValueError, RecursionError) as exc:
        raise CheckpointError(f"checkpoint {path} is unreadable: {' '.join(str(exc).split())}") from None
    if not isinstance(manifest, dict) or manifest.get("manifest_sha256") != _manifest_digest(manifest):
        raise CheckpointError(f"checkpoint {path} is damaged (manifest checksum mismatch)")
    if len(blob) != manifest.get("bytes") or hashlib.sha256(blob).hexdigest() != manifest.get("sha256"):
        raise CheckpointError(f"checkpoint {path} is damaged (state size or checksum mismatch)")
    return manifest, blob


def verify(path: Path) -> dict:
    """The manifest of a checkpoint whose manifest and state match their sizes and checksums,
    else ``CheckpointError``."""
    return _load(path)[0]


def _signature(x) -> tuple:
    return np.shape(x), str(x.dtype if hasattr(x, "dtype") else np.asarray(x).dtype)


def _check_like(path: Path, template: Any, state: Any) -> None:
    want, want_def = jax.tree_util.tree_flatten_with_path(template)
    got, got_def = jax.tree_util.tree_flatten_with_path(state)
    if want_def != got_def:
        raise CheckpointMismatch(f"checkpoint {path} holds a differently structured state than this run's config")
    for (kp, a), (_, b) in zip(want, got):
        sa, sb = _signature(a), _signature(b)
        if sa != sb:
            raise CheckpointMismatch(
                f"checkpoint {path} does not match this run's config: {jax.tree_util.keystr(kp)} has shape "
                f"{sb[0]} {sb[1]} there but {sa[0]} {sa[1]} here"
            )


def _decode(path: Path, template: Any, blob: bytes) -> Any:
    try:
        state = serialization.from_bytes(template, blob)
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointMismatch(f"checkpoint {path} does not match this run's config: {exc}") from None
    _check_like(path, template, state)
    return state


def restore(path: Path, template: Any) -> tuple[Any, dict]:
    """``(state, manifest)`` of one verified checkpoint, shaped like ``template``."""
    manifest, blob = _load(path)
    return _decode(path, template, blob), manifest


def restore_latest(
    ckpt_dir: Path, template: Any, check: Callable[[dict], None] | None = None
) -> tuple[Any, dict, Path]:
    """The newest valid checkpoint; damaged newer ones are skipped with a ``CheckpointWarning``.

    ``check(manifest)`` runs on the chosen checkpoint's manifest before its state is read; its
    exceptions, like ``CheckpointMismatch``, propagate (they are not damage)."""
    candidates = list_checkpoints(ckpt_dir)
    if not candidates:
        raise CheckpointError(f"no checkpoint in {ckpt_dir}")
    for path in reversed(candidates):
        try:
            manifest, blob = _load(path)
        except CheckpointError as exc:
            warnings.warn(f"{exc}; falling back to an older checkpoint", CheckpointWarning, stacklevel=2)
            continue
        if check is not None:
            check(manifest)
        return _decode(path, template, blob), manifest, path
    raise CheckpointError(f"every checkpoint in {ckpt_dir} is damaged")
