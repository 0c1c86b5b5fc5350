"""One writer per run directory: ``<run>/.lock``.

The writer holds an exclusive ``flock`` on ``<run>/.lock`` (which also records its PID, for the
message) for as long as it runs. The kernel drops the lock when the process dies, however it
dies, so a lock file left by a killed run is recognised as stale and taken over; a live writer
makes a second one refuse with ``ConfigError``. Where ``flock`` is unavailable the PID alone
decides (a lock whose process no longer exists is stale).
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from jaxtp.validation import ConfigError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

LOCK_FILE = ".lock"


def _read_pid(path: Path):
    try:
        return int(Path(path).read_text().strip())
    except (OSError, ValueError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunLock:
    """``with RunLock(run_dir):`` holds the run directory for this process."""

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / LOCK_FILE
        self.fd = None

    def _refuse(self):
        pid = _read_pid(self.path)
        who = f"process {pid}" if pid is not None else "another process"
        raise ConfigError(
            f"run directory {self.path.parent} is in use by {who} (a training run writes there); "
            f"wait for it to finish or stop it first"
        )

    def _acquire_flock(self) -> bool:
        """True when held; False when flock is unsupported here; raises when another holds it."""
        if fcntl is None:
            return False
        for _ in range(10):
            try:  # O_NOFOLLOW: a planted link never makes the lock write (truncate) a file elsewhere
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
            except OSError as exc:
                if self.path.is_symlink():
                    raise ConfigError(f"lock file {self.path} is a symbolic link; a run never follows links") from None
                raise exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    self._refuse()
                if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                    return False
                raise
            # The previous holder may have unlinked the file between our open and our flock.
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, str(os.getpid()).encode())
                os.fsync(fd)
                self.fd = fd
                return True
            os.close(fd)
        raise ConfigError(f"could not lock {self.path}: it keeps being replaced")

    def _acquire_pid(self) -> None:
        while True:
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pid = _read_pid(self.path)
                if pid is not None and pid != os.getpid() and _alive(pid):
                    self._refuse()
                self.path.unlink(missing_ok=True)  # stale: its process is gone
                continue
            os.write(fd, str(os.getpid()).encode())
            os.close(fd)
            return

    def __enter__(self):
        if fcntl is None or not self._acquire_flock():
            self._acquire_pid()
        return self

    def __exit__(self, *exc):
        if _read_pid(self.path) == os.getpid():
            self.path.unlink(missing_ok=True)
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
