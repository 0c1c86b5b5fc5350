"""Shared command-line conventions: bad input exits with status 2 and one line; ``--debug``
shows the traceback instead; the library's log lines (``logging`` under ``jaxtp``) go to stderr
while a script runs, warnings as ``warning: <message>``."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import traceback
from typing import Any, Callable, Sequence

from jaxtp.validation import ConfigError, check_finite_tree

USER_ERRORS = (ConfigError, ValueError, FileNotFoundError, NotADirectoryError, PermissionError, OSError)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with exit status 2 and a single-line message for unknown flags and values."""

    def error(self, message: str):  # pragma: no cover - argparse calls this
        message = " ".join(message.split())  # a value with a line break stays on the line
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def json_text(payload: Any, what: str = "the result", indent: int | None = None) -> str:
    """``payload`` as strict JSON (never ``NaN`` or ``Infinity``): a non-finite number raises
    ``ConfigError`` naming its key path, which ``run_main`` turns into exit 2 with one line."""
    check_finite_tree(what, payload)
    return json.dumps(payload, allow_nan=False, indent=indent)


def print_json(payload: Any, what: str = "the result") -> None:
    """One strict JSON object on one line of stdout (see ``json_text``)."""
    sys.stdout.write(json_text(payload, what) + "\n")
    sys.stdout.flush()


def add_debug_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", help="show the full traceback on errors")


class _StderrHandler(logging.Handler):
    """Log lines on the current ``sys.stderr`` (looked up at each line, so a replaced stream,
    e.g. pytest's, is honoured): ``<message>``, or ``warning: <message>`` from WARNING up."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            prefix = "warning: " if record.levelno >= logging.WARNING else ""
            sys.stderr.write(prefix + record.getMessage() + "\n")
            sys.stderr.flush()
        except Exception:  # pragma: no cover - logging's own convention
            self.handleError(record)


@contextlib.contextmanager
def stderr_logging(level: int = logging.INFO):
    """While active, the ``jaxtp`` loggers' records of ``level`` and up go to stderr."""
    logger = logging.getLogger("jaxtp")
    handler, old_level = _StderrHandler(), logger.level
    logger.addHandler(handler)
    logger.setLevel(level)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(old_level)


def run_main(main: Callable[[Sequence[str] | None], int | None], argv: Sequence[str] | None = None) -> None:
    """Call ``main(argv)`` with the library's log lines on stderr; a user error becomes
    ``error: <message>`` on stderr and exit 2."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    try:
        with stderr_logging():
            code = main(args)
    except USER_ERRORS as exc:
        if debug:
            traceback.print_exc()
        message = " ".join(str(exc).split()) or type(exc).__name__
        sys.stderr.write(f"error: {message}\n")
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        raise SystemExit(130) from None
    except (MemoryError, RuntimeError) as exc:  # the resource estimate's safety net
        if not isinstance(exc, MemoryError) and "RESOURCE_EXHAUSTED" not in str(exc):
            raise
        if debug:
            traceback.print_exc()
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        sys.stderr.write(f"error: out of memory ({' '.join(first.split())[:200]}); see train.py --dry-run\n")
        raise SystemExit(2) from None
    raise SystemExit(code or 0)
