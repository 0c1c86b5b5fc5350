"""The files of a run directory besides checkpoints: ``config.json``, ``metrics.csv``,
``final.json``; each written atomically (temporary file, then rename), so a kill never leaves a
truncated one. Write failures (a full disk, a read-only directory) become ``RunWriteError``."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import os
import shlex
from pathlib import Path

from jaxtp.config import TrainConfig
from jaxtp.run.safe_paths import read_bytes
from jaxtp.validation import ConfigError, check_int_range

RESUMABLE_FIELDS = ("iterations", "max_bad_updates")  # may differ when a run is resumed


def resume_command(run_dir: Path) -> str:
    """The command that resumes ``run_dir``, its path shell-quoted."""
    return f"python scripts/train.py --out {shlex.quote(str(run_dir))} --resume"


class RunWriteError(OSError):
    """A run file could not be written; the message says what, why, and how to resume."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "write failed"


@contextlib.contextmanager
def writing(what: str, run_dir: Path):
    """Turn an ``OSError`` while writing ``what`` into a one-line ``RunWriteError``."""
    try:
        yield
    except RunWriteError:
        raise
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        raise RunWriteError(
            f"cannot write {what} in {run_dir}: {reason}; the checkpoints already in "
            f"{Path(run_dir) / 'checkpoints'} are intact; fix it, then resume with: {resume_command(run_dir)}"
        ) from exc


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``path`` through a temporary file and a rename: the rename replaces a symbolic link
    at ``path`` instead of writing through it, and the temporary file is created anew
    (``O_EXCL | O_NOFOLLOW``), so no file outside the run directory is ever written."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    if os.path.lexists(tmp):
        os.unlink(tmp)  # a leftover (or a planted link): removed, never followed
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
        with os.fdopen(fd, "w", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def save_config(run_dir: Path, cfg: TrainConfig, n_seeds: int, preset: str | None = None) -> None:
    """``config.json``: ``{"config": {...}, "seeds": S[, "preset": name]}``."""
    data: dict = {"config": cfg.to_dict(), "seeds": max(n_seeds, 1)}
    if preset is not None:
        data["preset"] = preset
    atomic_write_text(Path(run_dir) / "config.json", json.dumps(data, indent=2))


def load_run_info(run_dir: Path, flag: str | None = None) -> tuple[TrainConfig, int, str | None]:
    """``(config, seeds, preset or None)`` of an existing run directory; ``ConfigError`` (naming
    ``flag``, e.g. ``--out``, when given) when it holds none or a broken one."""
    run_dir = Path(run_dir)
    path = run_dir / "config.json"
    where = f"{flag}: " if flag else ""
    if not run_dir.exists():
        raise ConfigError(f"{where}run directory {run_dir} does not exist")
    if not run_dir.is_dir():
        raise ConfigError(f"{where}{run_dir} is not a directory")
    if not path.is_file():
        raise ConfigError(f"{where}{run_dir} is not a training run (no config.json)")
    try:
        data = json.loads(read_bytes(path, "config.json"))
        preset = data.get("preset")
        if preset is not None and not isinstance(preset, str):
            raise TypeError(f"preset must be a name, got {preset!r}")
        seeds = check_int_range("seeds", data["seeds"], 1)
        return TrainConfig(**data["config"]), seeds, preset
    except (ValueError, KeyError, TypeError, AttributeError, RecursionError) as exc:
        raise ConfigError(f"{path} is not a valid run config: {' '.join(str(exc).split())}") from None


def load_config(run_dir: Path, flag: str | None = None) -> tuple[TrainConfig, int]:
    """``(config, seeds)`` of an existing run directory; ``ConfigError`` when it holds none."""
    cfg, seeds, _ = load_run_info(run_dir, flag)
    return cfg, seeds


def config_difference(saved: dict, requested: TrainConfig) -> str | None:
    """The first field (outside ``RESUMABLE_FIELDS``) where ``requested`` differs from the saved
    config dict, as ``"field is X here but Y in <where>"`` text; None when they agree."""
    for f in dataclasses.fields(TrainConfig):
        if f.name in RESUMABLE_FIELDS or f.name not in saved:
            continue
        a, b = saved[f.name], getattr(requested, f.name)
        if a != b:
            return f"config field {f.name} is {b!r} here but {a!r}"
    return None


def check_resume_config(saved: TrainConfig, requested: TrainConfig) -> None:
    """Refuse to resume with a config that differs in any field but ``RESUMABLE_FIELDS``."""
    diff = config_difference(saved.to_dict(), requested)
    if diff:
        raise ConfigError(f"cannot resume: {diff} in the saved run")


def write_metrics_csv(path: Path, rows: list[dict]) -> None:
    fields = list(rows[0]) if rows else ["iteration", "seed"]
    for r in rows:  # rows from an older version may lack later columns
        fields += [k for k in r if k not in fields]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())
