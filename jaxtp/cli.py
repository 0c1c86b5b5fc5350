"""Shared command-line conventions: bad input exits with status 2 and one line; ``--debug``
shows the traceback instead."""

from __future__ import annotations

import argparse
import sys
import traceback
from typing import Callable, Sequence

from jaxtp.validation import ConfigError

USER_ERRORS = (ConfigError, ValueError, FileNotFoundError, NotADirectoryError, PermissionError, OSError)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with exit status 2 and a single-line message for unknown flags and values."""

    def error(self, message: str):  # pragma: no cover - argparse calls this
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def parse_bool(text: str) -> bool:
    """``true/false, yes/no, on/off, 1/0`` (any case) for boolean flags."""
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise ConfigError(f"expected true or false, got {text!r}")


def add_debug_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", help="show the full traceback on errors")


def run_main(main: Callable[[Sequence[str] | None], int | None], argv: Sequence[str] | None = None) -> None:
    """Call ``main(argv)``; a user error becomes ``error: <message>`` on stderr and exit 2."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    try:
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
    raise SystemExit(code or 0)
