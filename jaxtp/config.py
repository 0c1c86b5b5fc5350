"""Training configuration: a frozen dataclass whose defaults are the paper's Table 3.

Presets: ``paper`` (Table 3 exactly), ``quick`` (a few minutes on 2 CPU cores, still learning to
near-LQR quality on stationary targets) and ``tiny`` (seconds, for tests). Every field can be
overridden (``dataclasses.replace``, or from text with ``parse_overrides``: ``scripts/train.py
--field value`` and ``scripts/reproduce.py --override field=value``).
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import TYPE_CHECKING, Any, Callable, Iterable

from jaxtp.validation import (
    ANGLE_LIMIT_DEG,
    ConfigError,
    check_angle_deg,
    check_float32,
    check_int_range,
    check_seed,
)

if TYPE_CHECKING:  # (imported when called: the scripts validate a config before importing JAX)
    from jaxtp.envs.plane import EnvParams

TARGET_MODES = ("stationary", "moving", "mixed")
POLICY_ARCHS = ("mlp", "gru")
MATMUL_DTYPES = ("float32", "bfloat16")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    # --- task (Table 3) ---
    episode_steps: int = 200  # T
    episodes_per_iteration: int = 10  # E
    iterations: int = 150  # I
    memory_size: int = 1500  # M (episodes)
    rotation_deg: float = 0.0  # gamma during training, degrees
    dt: float = 0.02
    kappa: float = 5.0
    process_noise: float = 0.001  # zeta (std), position, velocity and acceleration
    obs_noise: float = 0.001  # xi (std), position and velocity
    x_max: float = 1.0
    v_max: float = 1.0
    u_max: float = 1.0
    targets: str = "stationary"  # training targets: stationary | moving | mixed
    mixed_moving_fraction: float = 0.5  # share of moving targets when targets == "mixed"
    # --- transition model upsilon ---
    transition_hidden: int = 256
    transition_lr: float = 5e-4
    transition_batches: int = 30  # n_upsilon
    transition_batch_size: int = 1024  # N_upsilon
    transition_window: int = 0  # 0: whole episodes (paper); W > 0: one random W-step window per episode
    nll_eps: float = 1e-6
    delta_scale: float = 0.05  # fixed output scale of the mu^dx head (1.0: plain Dense head)
    # --- policy pi ---
    policy_arch: str = "mlp"  # mlp (paper text) | gru (Table 3's label)
    policy_hidden: int = 256
    policy_lr: float = 5e-4
    policy_batches: int = 30  # n_pi
    policy_batch_size: int = 1024  # N_pi
    warmup_steps: int = 30  # w
    unroll_steps: int = 20  # r
    # x_g of the velocity components in the policy loss: the appendix's 0 (only the position
    # counts); the LQR's Q weighs the velocity error by 0.1 (docs/rotation).
    velocity_gain: float = 0.0
    policy_rollouts: int = 0  # 0: floor(T/w) rollouts at offsets k*w (paper); R > 0: R random offsets
    policy_delay: int = 0  # iterations before pi starts learning (0: from the first, as the paper)
    # --- choices the paper leaves open (defaults: the paper's reading) ---
    imagine_sample_transition: bool = True  # reparametrized sample (True) or mean in imagination
    imagine_sample_policy: bool = True  # reparametrized action sample (True) or the mean
    grad_clip: float = 0.0  # global-norm clipping of both models' gradients; 0 = off
    matmul_dtype: str = "float32"  # bfloat16: bf16 GRU dots with float32 accumulation
    data_parallel: bool = True  # split each batch of episodes over all devices (no-op on one)
    max_bad_updates: int = 5  # consecutive non-finite updates tolerated per model before stopping
    # --- metrics ---
    ar_horizon: int = 100  # auto-regressive prediction horizon of the prediction metric
    seed: int = 0

    def __post_init__(self):
        validate(self)

    @property
    def moving_fraction(self) -> float:
        return {"stationary": 0.0, "moving": 1.0, "mixed": self.mixed_moving_fraction}[self.targets]

    @property
    def rollout_starts(self) -> tuple[int, ...]:
        """Paper rollouts: offsets ``k * w`` for ``k < floor(T / w)`` whose ``w + r`` steps fit."""
        T, w, r = self.episode_steps, self.warmup_steps, self.unroll_steps
        return tuple(k * w for k in range(T // w) if k * w + w + r <= T)

    def env_params(self) -> EnvParams:
        """The training environment's ``EnvParams``."""
        from jaxtp.envs.plane import EnvParams

        return EnvParams(
            dt=self.dt,
            kappa=self.kappa,
            u_max=self.u_max,
            x_max=self.x_max,
            v_max=self.v_max,
            zeta_x=self.process_noise,
            zeta_v=self.process_noise,
            zeta_a=self.process_noise,
            xi_x=self.obs_noise,
            xi_v=self.obs_noise,
            rotation_deg=self.rotation_deg,
            moving_fraction=self.moving_fraction,
            episode_steps=self.episode_steps,
        ).validate()

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


_POSITIVE_INTS = (
    "episode_steps",
    "episodes_per_iteration",
    "iterations",
    "memory_size",
    "transition_hidden",
    "transition_batches",
    "transition_batch_size",
    "policy_hidden",
    "policy_batches",
    "policy_batch_size",
    "warmup_steps",
    "unroll_steps",
    "ar_horizon",
    "max_bad_updates",
)
_POSITIVE_FLOATS = ("delta_scale", "dt", "kappa", "x_max", "v_max", "u_max", "transition_lr", "policy_lr", "nll_eps")
_NON_NEGATIVE_FLOATS = ("process_noise", "obs_noise", "grad_clip", "velocity_gain")
_BOOLS = ("imagine_sample_transition", "imagine_sample_policy", "data_parallel")


def validate(cfg: TrainConfig) -> None:
    """Raise ``ConfigError`` naming the first bad field and its value. Integers must fit int32
    (JAX's integer type here: iteration counters, shapes, ``policy_delay`` against the iteration;
    ``seed`` uint32, its PRNG key), reals float32 (the dtype the model computes in), each
    constraint checked on the float32 value."""

    def name(n):
        return f"config field {n}"

    for n in _POSITIVE_INTS:
        check_int_range(name(n), getattr(cfg, n), lo=1)
    for n in ("transition_window", "policy_rollouts", "policy_delay"):
        check_int_range(name(n), getattr(cfg, n), lo=0)
    check_seed(name("seed"), cfg.seed)
    for n in _POSITIVE_FLOATS:
        check_float32(name(n), getattr(cfg, n), "positive", positive=True)
    for n in _NON_NEGATIVE_FLOATS:
        check_float32(name(n), getattr(cfg, n), "non-negative", lambda x: x >= 0)
    check_angle_deg(name("rotation_deg"), cfg.rotation_deg, ANGLE_LIMIT_DEG)
    check_float32(name("mixed_moving_fraction"), cfg.mixed_moving_fraction, "in [0, 1]", lambda x: 0 <= x <= 1)
    for n in _BOOLS:
        if not isinstance(getattr(cfg, n), bool):
            raise ConfigError(f"{name(n)} must be true or false, got {getattr(cfg, n)!r}")
    for n, choices in (("targets", TARGET_MODES), ("policy_arch", POLICY_ARCHS), ("matmul_dtype", MATMUL_DTYPES)):
        if getattr(cfg, n) not in choices:
            raise ConfigError(f"{name(n)} must be one of {', '.join(choices)}, got {getattr(cfg, n)!r}")
    T, w, r = cfg.episode_steps, cfg.warmup_steps, cfg.unroll_steps
    if w + r > T:
        raise ConfigError(f"warmup_steps + unroll_steps must be <= episode_steps, got {w} + {r} > {T}")
    if cfg.transition_window > T:
        raise ConfigError(
            f"config field transition_window must be at most episode_steps ({T}), got {cfg.transition_window}"
        )
    if w + cfg.ar_horizon > T:
        raise ConfigError(f"warmup_steps + ar_horizon must be <= episode_steps, got {w} + {cfg.ar_horizon} > {T}")
    if cfg.memory_size < cfg.episodes_per_iteration:
        raise ConfigError(
            f"config field memory_size must be at least episodes_per_iteration ({cfg.episodes_per_iteration}), "
            f"got {cfg.memory_size}"
        )


PRESETS: dict[str, dict] = {
    "paper": {},
    "quick": dict(
        iterations=100,
        transition_hidden=128,
        policy_hidden=128,
        transition_batches=10,
        transition_batch_size=64,
        policy_batches=10,
        policy_batch_size=64,
        # The paper's 5e-4: at 2e-3 the one-step MSE jumped ~10x between iterations up to the
        # last one, and J with it (README, Presets).
        transition_lr=5e-4,
        policy_lr=5e-4,
        policy_delay=8,
    ),
    "tiny": dict(
        iterations=6,
        memory_size=60,
        transition_hidden=32,
        policy_hidden=32,
        transition_batches=8,
        transition_batch_size=16,
        policy_batches=8,
        policy_batch_size=16,
        transition_lr=3e-3,
        policy_lr=3e-3,
    ),
}


def preset(name: str, **overrides) -> TrainConfig:
    """The named preset with ``overrides`` applied."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return TrainConfig(**{**PRESETS[name], **overrides})


def parse_bool(text: str) -> bool:
    """``true/false, yes/no, on/off, 1/0`` (any case) for boolean fields."""
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise ConfigError(f"expected true or false, got {text!r}")


def field_parsers() -> dict[str, Callable[[str], Any]]:
    """Per ``TrainConfig`` field, the function that turns its text into a value (``int``,
    ``float``, ``str`` or ``parse_bool``, by the type of the default); argparse ``type=``s."""
    kinds: dict[type, Callable[[str], Any]] = {bool: parse_bool, int: int, float: float, str: str}
    return {f.name: kinds[type(f.default)] for f in dataclasses.fields(TrainConfig)}


def parse_overrides(source: Iterable[str] | argparse.Namespace, flag: str = "--override") -> dict[str, Any]:
    """Config overrides ``{field: value}`` from ``FIELD=VALUE`` texts (``["iterations=3",
    "policy-lr=1e-3"]``, each typed by its field; ``ConfigError`` naming ``flag`` and the bad
    item), or from an argparse namespace with one attribute per field, already typed by
    ``field_parsers`` (None: not given)."""
    parsers = field_parsers()
    if isinstance(source, argparse.Namespace):
        return {name: getattr(source, name) for name in parsers if getattr(source, name, None) is not None}
    out = {}
    for item in source:
        name, sep, value = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in parsers:
            raise ConfigError(f"{flag} must be FIELD=VALUE with a config field, got {item!r}")
        parse = parsers[name]
        try:
            out[name] = parse(value)
        except ValueError:
            kind = "bool" if parse is parse_bool else getattr(parse, "__name__", "value")
            raise ConfigError(f"{flag} {name} needs a {kind}, got {value!r}") from None
    return out
