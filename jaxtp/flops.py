"""Analytic matmul FLOP counts of Algorithms 2 and 3 (multiply-adds count 2); used by the benchmarks
and by the resource estimate (``jaxtp.resources``).

Backward passes cost about twice the forward matmuls (gradients w.r.t. inputs and weights),
so a forward+backward step counts 3x its forward FLOPs. Elementwise work is not counted.
"""

from __future__ import annotations

from jaxtp.config import TrainConfig


def gru_step(n_in: int, H: int) -> int:
    return 2 * (n_in * 3 * H + H * 3 * H)


def transition_head(H: int, D: int) -> int:
    return 2 * (H * D + D * 8)


def policy_step(cfg: TrainConfig) -> int:
    P = cfg.policy_hidden
    if cfg.policy_arch == "gru":
        return gru_step(8, P) + 2 * (P * P + P * 4)
    return 2 * (8 * P + P * P + P * 4)


def alg2_batch(cfg: TrainConfig) -> int:
    """One transition update: teacher-forced forward + backward over every step of N episodes."""
    H = cfg.transition_hidden
    steps = cfg.transition_window or cfg.episode_steps
    fwd = gru_step(6, H) + transition_head(H, H)
    return 3 * fwd * steps * cfg.transition_batch_size


def alg3_batch(cfg: TrainConfig, cached: bool = False) -> int:
    """One policy update: forward-only warm-up (w GRU steps, one head), then r imagined steps:
    the transition forward and backward to its inputs only (its weights are constants: 2x),
    the policy forward and backward (3x). ``cached``: the warm-ups are computed once per
    iteration for the ``M * R`` (slot, offset) pairs (``jaxtp.warm_cache``, fixed offsets only),
    so a batch does ``1 / n_pi`` of those instead of its own."""
    H = cfg.transition_hidden
    rollouts = cfg.policy_rollouts or len(cfg.rollout_starts)
    n = cfg.policy_batch_size * rollouts
    warm = cfg.warmup_steps * gru_step(6, H) + transition_head(H, H)
    imagine = cfg.unroll_steps * (2 * (gru_step(6, H) + transition_head(H, H)) + 3 * policy_step(cfg))
    if cached and not cfg.policy_rollouts:
        return n * imagine + cfg.memory_size * rollouts * warm // cfg.policy_batches
    return n * (warm + imagine)
