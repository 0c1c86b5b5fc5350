"""A run touches nothing outside its directory: symbolic links inside it are never followed.

``read_bytes`` refuses a link (``O_NOFOLLOW``); ``check_not_link`` refuses a linked folder
(``checkpoints/``, ``snapshots/``) before anything is written into it; ``remove_tree`` removes
a link itself, never what it points to (``shutil.rmtree`` does not follow links below the top).
The run directory itself may be a link: the user named it.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from jaxtp.validation import ConfigError

NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)


class LinkRefused(ConfigError):
    """A symbolic link inside a run directory where a real file or folder must be."""


def _target(path: Path) -> str:
    try:
        return os.readlink(path)
    except OSError:
        return "?"


def check_not_link(path: Path, what: str) -> Path:
    """``path`` unless it is a symbolic link (``LinkRefused`` naming it and its target)."""
    path = Path(path)
    if path.is_symlink():
        raise LinkRefused(
            f"{what} {path} is a symbolic link (to {_target(path)}); a run never follows links out of its directory"
        )
    return path


def read_bytes(path: Path, what: str = "file") -> bytes:
    """The bytes of ``path``, refusing a symbolic link."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | NOFOLLOW)
    except OSError as exc:
        if path.is_symlink():
            raise LinkRefused(f"{what} {path} is a symbolic link (to {_target(path)}); not followed") from None
        raise exc
    with os.fdopen(fd, "rb") as f:
        return f.read()


def remove_tree(path: Path) -> None:
    """Remove ``path``: a link or file by unlinking it, a folder with everything in it; a link
    is never followed. Missing paths are fine."""
    path = Path(path)
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        path.unlink(missing_ok=True)
    elif path.is_dir():
        shutil.rmtree(path)
