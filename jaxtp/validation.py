"""Early, readable checks of user input, run before any JAX tracing where the values are concrete.

No JAX import at module level: the scripts check their input before paying for it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


class ConfigError(ValueError):
    """A bad configuration value; the message names the field and the value."""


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
    "dt": (lambda a: a > 0, "positive"),
    "kappa": (lambda a: a > 0, "positive"),
    "u_max": (lambda a: a > 0, "positive"),
    "x_max": (lambda a: a > 0, "positive"),
    "v_max": (lambda a: a > 0, "positive"),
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
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got {shown}")
    det = np.linalg.det(arr)
    if np.any(np.abs(det) < MIN_MAP_DET):
        raise ConfigError(
            f"{name} must be invertible (|det| >= {MIN_MAP_DET:g}), got {shown} with det {np.min(np.abs(det)):.3g}"
        )
    return arr


def check_params_concrete(params) -> None:
    """Validate an ``EnvParams``: every concrete field finite and in range; ``episode_steps``
    a positive int. Traced fields are skipped. Raises ``ConfigError`` naming field and value."""
    steps = params.episode_steps
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps <= 0:
        raise ConfigError(f"EnvParams.episode_steps must be a positive integer, got {steps!r}")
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
        ok, must = rule
        if not np.all(np.isfinite(arr)) or not np.all(ok(arr)):
            raise ConfigError(f"EnvParams.{field.name} must be finite and {must}, got {value!r}")


def check_shape(name: str, array, shape: tuple) -> None:
    """Raise ``ValueError`` unless ``array``'s trailing dims equal ``shape``."""
    got = tuple(np.shape(array))
    if got[len(got) - len(shape) :] != tuple(shape) or len(got) < len(shape):
        raise ValueError(f"{name} must have trailing shape {shape}, got {got}")


def is_finite_number(value) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False
