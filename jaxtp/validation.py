"""One check per kind of user input, run before anything is written, compiled or allocated.

Each check validates in the dtype and the range the computation will use (JAX computes in int32
and float32 here), raises ``ConfigError`` naming the input and the bad value, and returns the
checked value:

- integers: ``check_int_range`` (int32 by default; ``check_seed`` for PRNG seeds, uint32);
- reals: ``check_float32`` (finite in float32, and the constraint holds on the float32 value:
  ``1e308`` is infinite there and ``1e-50`` is 0); ``check_angle_deg`` for angles in degrees;
  ``parse_float_list`` and ``check_matrix2x2`` / ``parse_matrix2x2`` for lists and 2x2 maps;
- sizes: ``check_list_length``; memory and time of a training config: ``jaxtp.resources``;
- paths: ``check_out_dir`` (an output folder: never ``""``, never a file, writable) and
  ``check_existing_dir``;
- resumed runs: ``check_resume_fields`` (which saved values a resume may change).

No JAX import at module level: the scripts check their input before paying for it.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np


class ConfigError(ValueError):
    """A bad configuration value; the message names the field and the value."""


INT32_MAX = 2**31 - 1
UINT32_MAX = 2**32 - 1
F32_MAX = float(np.finfo(np.float32).max)  # 3.4e38
F32_TINY = float(np.finfo(np.float32).tiny)  # 1.2e-38: smaller positive numbers are flushed to 0 on CPU
ANGLE_LIMIT_DEG = 360.0  # every rotation has a representative in [-360, 360]
NAME_MAX = 255  # bytes per path component (Linux)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:60] + "..." + text[-12:]


# ------------------------------------------------------------------------------------------
# Numbers


def is_int(value) -> bool:
    """An integer that is not a bool (``True`` is no size)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def check_int_range(name: str, value, lo: int = 0, hi: int = INT32_MAX, what: str | None = None) -> int:
    """``value`` as an int in ``[lo, hi]`` (default: non-negative int32)."""
    if what is None:
        what = {0: "a non-negative integer", 1: "a positive integer"}.get(lo, f"an integer of at least {lo}")
    if not is_int(value) or value < lo:
        raise ConfigError(f"{name} must be {what}, got {_short(value)}")
    if value > hi:
        why = " (int32, the integer type JAX computes in)" if hi == INT32_MAX else ""
        raise ConfigError(f"{name} must be {what}, at most {hi}{why}, got {_short(value)}")
    return int(value)


def check_seed(name: str, value, count: int = 1) -> int:
    """A PRNG seed: JAX's keys hold 32 bits (``PRNGKey(2**32)`` silently equals ``PRNGKey(0)``),
    so ``value .. value + count - 1`` must lie in ``[0, 2**32)``."""
    if not is_int(value) or not 0 <= value <= UINT32_MAX:
        raise ConfigError(f"{name} must be an integer in [0, 2**32) (JAX's 32-bit keys), got {_short(value)}")
    seed = int(value)
    if seed + count - 1 > UINT32_MAX:
        raise ConfigError(
            f"{name} {seed} with {count} seeds reaches {seed + count - 1}, beyond 2**32 - 1 (JAX's 32-bit keys)"
        )
    return seed


def _real(value) -> float | None:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    try:
        return float(value)
    except OverflowError:  # an int beyond float64
        return math.inf if value > 0 else -math.inf


def as_float32(value: float) -> float:
    """``value`` rounded to float32 (inf when it overflows), as a Python float."""
    with np.errstate(over="ignore"):
        return float(np.float32(value))


def check_float32(
    name: str,
    value,
    must: str = "finite",
    ok: Callable[[float], bool] | None = None,
    positive: bool = False,
    shown: Any = None,
) -> float:
    """``value`` as a float that is finite in float32 and, on its float32 value, satisfies
    ``ok`` (described by ``must``); ``positive``: at least float32's smallest normal number
    (XLA on CPU flushes smaller ones to 0). ``shown``: what the message quotes (the user's text)."""
    v = _real(value)
    head = f"{name} must be a finite number, {must}, got {_short(value if shown is None else shown)}"
    if v is None or not math.isfinite(v):
        raise ConfigError(head)
    f = as_float32(v)
    if not math.isfinite(f):
        raise ConfigError(f"{head} (beyond float32's range +-3.4e38, the dtype computed in)")
    if positive and f < F32_TINY:
        raise ConfigError(head + (f" (below {F32_TINY:.3g}, it computes as 0 in float32)" if v > 0 else ""))
    if ok is not None and not ok(f):
        raise ConfigError(head)
    return v


def parse_float(name: str, text) -> float:
    """A number from text (``ConfigError`` naming ``name`` and the text)."""
    try:
        return float(str(text).strip())
    except ValueError:
        raise ConfigError(f"{name} must be a number, got {_short(text)}") from None


def check_angle_deg(name: str, value, limit: float = ANGLE_LIMIT_DEG) -> float:
    """An angle in degrees (a number or its text), finite in float32 and within ``+-limit``."""
    v = parse_float(name, value) if isinstance(value, str) else value
    shown = value.strip() if isinstance(value, str) else None
    return check_float32(name, v, f"in [-{limit:g}, {limit:g}] degrees", lambda x: abs(x) <= limit, shown=shown)


def parse_float_list(name: str, text, max_items: int, check: Callable[[str, Any], float]) -> list[float]:
    """Comma-separated numbers (``"-90,0,45.5"``), each through ``check(name, item_text)``;
    refuses empty lists and items and more than ``max_items``."""
    raw = str(text).strip()
    if not raw:
        raise ConfigError(f"{name} must be a comma-separated list of numbers, got {_short(text)}")
    items = raw.split(",")
    check_list_length(name, items, max_items)
    out = []
    for item in items:
        if not item.strip():
            raise ConfigError(f"{name} has an empty item in {_short(text)}")
        try:
            out.append(check(name, item.strip()))
        except ConfigError as exc:
            raise ConfigError(f"{exc} (item {item.strip()!r} of {name})") from None
    return out


def check_list_length(name: str, items: Sequence, max_items: int, min_items: int = 1) -> None:
    if not min_items <= len(items) <= max_items:
        raise ConfigError(f"{name} must have {min_items} to {max_items} items, got {len(items)}")


def check_matrix2x2(name: str, values, max_abs: float = F32_MAX) -> np.ndarray:
    """A 2x2 map ``[[m11, m12], [m21, m22]]`` from 4 numbers (flat, row-major) or a 2x2 nested
    sequence; every entry finite in float32 and at most ``max_abs`` in magnitude. Returns a
    float32 ``[2, 2]`` array."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{name} must be 4 numbers m11,m12,m21,m22, got {_short(values)}") from None
    if arr.size != 4 or arr.ndim not in (1, 2) or (arr.ndim == 2 and arr.shape != (2, 2)):
        raise ConfigError(f"{name} must be 4 numbers m11,m12,m21,m22, got {arr.size} in shape {arr.shape}")
    for v in arr.ravel():
        check_float32(name, float(v), f"of magnitude at most {max_abs:g}", lambda x: abs(x) <= max_abs)
    return arr.reshape(2, 2).astype(np.float32)


def parse_matrix2x2(name: str, text, max_abs: float = F32_MAX) -> np.ndarray:
    """``"m11,m12,m21,m22"`` as ``check_matrix2x2`` does it."""
    items = [s.strip() for s in str(text).split(",")]
    if len(items) != 4 or not all(items):
        raise ConfigError(f"{name} must be 4 comma-separated numbers m11,m12,m21,m22, got {_short(text)}")
    return check_matrix2x2(name, [parse_float(name, s) for s in items], max_abs)


def is_finite_number(value) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError, OverflowError):
        return False


def check_shape(name: str, array, shape: tuple) -> None:
    """Raise ``ValueError`` unless ``array``'s trailing dims equal ``shape``."""
    got = tuple(np.shape(array))
    if got[len(got) - len(shape) :] != tuple(shape) or len(got) < len(shape):
        raise ValueError(f"{name} must have trailing shape {shape}, got {got}")


def check_finite_tree(name: str, payload) -> None:
    """Raise ``ConfigError`` naming the first non-finite number (by its key path) in a nest of
    dicts, lists and numbers (a result about to be printed or saved as JSON)."""

    def walk(x, path):
        if isinstance(x, Mapping):
            for k, v in x.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(x, (list, tuple)):
            for i, v in enumerate(x):
                walk(v, f"{path}[{i}]")
        elif isinstance(x, (float, np.floating)) and not math.isfinite(float(x)):
            raise ConfigError(
                f"{name}: {path or 'the value'} is {float(x)} (not a finite number; not printed as JSON); "
                "the inputs drive the computation out of float32's range"
            )

    walk(payload, "")


# ------------------------------------------------------------------------------------------
# Paths


def _first_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def check_out_dir(path, flag: str = "--out", create: bool = False) -> Path:
    """An output folder from text: not empty, not a file, no parent a file, names the file
    system accepts, and (as far as can be told without writing) writable. ``create``: also
    create it and prove it writable with a probe file. Nothing is written without ``create``."""
    text = os.fspath(path) if isinstance(path, os.PathLike) else path
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"{flag} must name a folder, got {_short(text)}")
    out = Path(text)
    for part in out.parts:
        if len(os.fsencode(part)) > NAME_MAX:
            raise ConfigError(f"{flag} {_short(text)}: a name in it is longer than {NAME_MAX} bytes")
    if os.path.lexists(out) and not out.is_dir():
        raise ConfigError(f"{flag} {out} exists and is not a directory")
    base = _first_existing(out)
    if base != out and not base.is_dir():
        raise ConfigError(f"{flag} {out} cannot be created: {base} is a file, not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {out} is not writable: {base} does not allow writing")
    if create:
        try:
            out.mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(prefix=".probe-", dir=out)
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise ConfigError(f"{flag} {out} is not writable: {exc.strerror or exc}") from None
    return out


def check_existing_dir(path, flag: str, must_hold: str | None = None, what: str = "folder") -> Path:
    """An existing folder from text (holding the file ``must_hold`` when given)."""
    text = os.fspath(path) if isinstance(path, os.PathLike) else path
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"{flag} must name a {what}, got {_short(text)}")
    p = Path(text)
    if not p.exists():
        raise ConfigError(f"{flag} {p}: {what} does not exist")
    if not p.is_dir():
        raise ConfigError(f"{flag} {p} is not a directory")
    if must_hold is not None and not (p / must_hold).is_file():
        raise ConfigError(f"{flag} {p} is not a {what} (no {must_hold})")
    return p


# ------------------------------------------------------------------------------------------
# Resumed runs


def check_resume_fields(
    saved: Mapping[str, Any], requested: Mapping[str, Any], changeable: Iterable[str], source: Mapping[str, str]
) -> None:
    """Refuse a resume that would change a saved value outside ``changeable``. ``source`` maps a
    field to the flag that set it without naming it (``"--preset quick"``, ``"--window50"``), so
    the message names the flag, the requested and the saved value."""
    changeable = set(changeable)
    for name, want in requested.items():
        if name in changeable or name not in saved or saved[name] == want:
            continue
        by = f"{source[name]}: " if name in source else ""
        raise ConfigError(
            f"cannot resume: {by}config field {name} is {_short(want)} here but {_short(saved[name])} in the saved "
            f"run (a resume may change only {', '.join(sorted(changeable))})"
        )


# ------------------------------------------------------------------------------------------
# EnvParams


def _concrete(value):
    """``value`` as a numpy array, or None when it is a tracer (checked at run time instead)."""
    from jax.core import Tracer

    if isinstance(value, Tracer):
        return None
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None


# field -> (predicate on a float array, what it must be)
_ENV_RULES = {
    "dt": (lambda a: a >= F32_TINY, "positive"),
    "kappa": (lambda a: a >= F32_TINY, "positive"),
    "u_max": (lambda a: a >= F32_TINY, "positive"),
    "x_max": (lambda a: a >= F32_TINY, "positive"),
    "v_max": (lambda a: a >= F32_TINY, "positive"),
    "zeta_x": (lambda a: a >= 0, "non-negative"),
    "zeta_v": (lambda a: a >= 0, "non-negative"),
    "zeta_a": (lambda a: a >= 0, "non-negative"),
    "xi_x": (lambda a: a >= 0, "non-negative"),
    "xi_v": (lambda a: a >= 0, "non-negative"),
    "rotation_deg": (lambda a: np.ones_like(a, bool), "finite"),
    "start_range": (lambda a: a >= 0, "non-negative"),
    "target_range": (lambda a: a >= 0, "non-negative"),
    "moving_fraction": (lambda a: (a >= 0) & (a <= 1), "in [0, 1]"),
    "max_target_speed": (lambda a: a >= 0, "non-negative"),
}


MIN_MAP_DET = 1e-6  # |det| below this counts as singular (the map would erase a direction of control)


def check_action_map(value, name: str = "EnvParams.action_map") -> np.ndarray:
    """A concrete action map ``[..., 2, 2]`` as float64: finite, ``|det| >= MIN_MAP_DET``.
    Raises ``ConfigError`` naming ``name`` and the value otherwise."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a 2x2 matrix of numbers, got {value!r}") from None
    if arr.shape[-2:] != (2, 2):
        raise ConfigError(f"{name} must have shape (2, 2), got shape {arr.shape}")
    shown = np.array2string(arr, separator=", ").replace("\n", "")
    with np.errstate(over="ignore"):
        finite = np.all(np.isfinite(arr.astype(np.float32)))  # the dtype the task computes in
    if not finite:
        raise ConfigError(f"{name} must be finite in float32, got {shown}")
    det = np.linalg.det(arr)
    if np.any(np.abs(det) < MIN_MAP_DET):
        raise ConfigError(
            f"{name} must be invertible (|det| >= {MIN_MAP_DET:g}), got {shown} with det {np.min(np.abs(det)):.3g}"
        )
    return arr


def check_params_concrete(params) -> None:
    """Validate an ``EnvParams``: every concrete field finite in float32 (the dtype the task
    computes in) and in range; ``episode_steps`` a positive int32. Traced fields are skipped.
    Raises ``ConfigError`` naming field and value."""
    steps = params.episode_steps
    if not is_int(steps) or not 0 < steps <= INT32_MAX:
        raise ConfigError(f"EnvParams.episode_steps must be a positive integer (int32), got {steps!r}")
    action_map = _concrete(getattr(params, "action_map", None))
    if action_map is not None:
        check_action_map(action_map)
    for field in dataclasses.fields(params):
        rule = _ENV_RULES.get(field.name)
        if rule is None:
            continue
        value = getattr(params, field.name)
        arr = _concrete(value)
        if arr is None:
            continue
        with np.errstate(over="ignore"):
            arr32 = arr.astype(np.float32)
        ok, must = rule
        if not np.all(np.isfinite(arr)) or not np.all(np.isfinite(arr32)) or not np.all(ok(arr32)):
            raise ConfigError(f"EnvParams.{field.name} must be finite in float32 and {must}, got {value!r}")
