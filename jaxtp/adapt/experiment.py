"""Running the protocol for a saved run: which agents, their params, the seeds, the
perturbations, and the numbers (host arrays) and the JSON object of ``scripts/adapt.py``.

Agents: the adapters ``map`` (pi through the inverse of the estimated map), ``residual``
(residual model + gradient MPC through it) and ``plan`` (the same MPC without adaptation: the
paper's model used for control), and the baselines ``none`` (pi, no adaptation),
``oracle`` (pi through the known inverse map), ``lqr`` and ``adaptive_lqr`` (the same map
estimator, the LQR acting through its inverse; the estimator reads the run's learned upsilon).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from jaxtp.validation import ConfigError

ADAPTERS = ("map", "residual", "plan")
BASELINES = ("none", "oracle", "lqr", "adaptive_lqr")


def check_adapters(names) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(names))
    for n in names:
        if n not in ADAPTERS:
            raise ConfigError(f"unknown adapter {n!r}; choose from {', '.join(ADAPTERS)}")
    return names


def make_agent(cfg, name: str):
    from jaxtp.adapt import estimator as es
    from jaxtp.adapt.agents import MapAgent
    from jaxtp.adapt.planner import PlanningAgent

    settings = es.EstimatorSettings(control_gain=cfg.dt * cfg.kappa)
    table = {
        "none": ("policy", "none"),
        "oracle": ("policy", "oracle"),
        "map": ("policy", "map"),
        "lqr": ("lqr", "none"),
        "adaptive_lqr": ("lqr", "map"),
    }
    if name == "residual":
        return PlanningAgent(cfg, adapt=True)
    if name == "plan":
        return PlanningAgent(cfg, adapt=False)
    base, mode = table[name]
    return MapAgent(cfg, base, mode, settings)


@dataclasses.dataclass(frozen=True)
class Perturbation:
    gamma: float
    action_map: tuple = ((1.0, 0.0), (0.0, 1.0))

    def label(self) -> str:
        if np.allclose(self.action_map, np.eye(2)):
            return f"γ = {self.gamma:g}°"
        m = np.asarray(self.action_map)
        return f"γ = {self.gamma:g}°, A = [{m[0, 0]:g}, {m[0, 1]:g}; {m[1, 0]:g}, {m[1, 1]:g}]"

    def matrix(self) -> np.ndarray:
        """``R(gamma) @ A``, float64 ``[2, 2]``."""
        g = np.deg2rad(self.gamma)
        R = np.array([[np.cos(g), -np.sin(g)], [np.sin(g), np.cos(g)]])
        return R @ np.asarray(self.action_map, np.float64)


@dataclasses.dataclass
class SeedPlan:
    seed_axis: bool  # params carry a training-seed axis
    count: int
    kind: str  # "training" | "noise"
    training_seeds: list  # the run's seeds used


def seed_plan(run, k: int) -> SeedPlan:
    if k < 1:
        raise ConfigError(f"--seeds must be at least 1, got {k}")
    if run.seeds >= k and run.seeds > 1:
        return SeedPlan(True, k, "training", [run.config.seed + i for i in range(k)])
    if run.seeds == 1:
        return SeedPlan(False, k, "noise", [run.config.seed])
    raise ConfigError(f"--seeds {k} exceeds the {run.seeds} training seeds of {run.path}")


def agent_params(run, plan: SeedPlan) -> dict:
    import jax
    import jax.numpy as jnp

    from jaxtp.baselines.lqr import LQRController

    state = jax.tree.map(lambda a: a[: plan.count], run.state) if plan.seed_axis else run.state
    return {
        "policy": state.policy_params,
        "transition": state.transition_params,
        "K": LQRController.params(run.config.kappa),
        "map": jnp.eye(2, dtype=jnp.float32),
    }


def run_agents(run, names, perturbations, schedule, plan: SeedPlan, noise_seed: int = 0, log=None) -> dict:
    """Every agent in ``names`` on every perturbation: ``{name: ProtocolOut}`` (host numpy,
    leading ``[P, S]``)."""
    import jax
    import jax.numpy as jnp

    from jaxtp.adapt.protocol import run_protocol

    cfg = run.config
    env0 = cfg.env_params().replace(rotation_deg=0.0)
    gammas = jnp.asarray([p.gamma for p in perturbations], jnp.float32)
    maps = jnp.asarray(np.array([p.action_map for p in perturbations]), jnp.float32)
    perts = jax.vmap(lambda g, m: env0.replace(rotation_deg=g, action_map=m))(gammas, maps)
    keys = jax.random.split(jax.random.PRNGKey(noise_seed), plan.count)
    params = agent_params(run, plan)
    out = {}
    for name in names:
        t = time.time()
        out[name] = jax.device_get(
            run_protocol(keys, make_agent(cfg, name), params, env0, perts, schedule, plan.seed_axis)
        )
        if log is not None:
            log(f"{name}: {time.time() - t:.1f} s")
    return out


def _blocks_json(J) -> list[dict]:
    """``J [S, n, 8]`` -> one entry per block: mean, per target (mean over seeds), per seed."""
    return [
        {"J": float(J[:, b].mean()), "J_per_target": J[:, b].mean(0).tolist(), "J_seeds": J[:, b].mean(-1).tolist()}
        for b in range(J.shape[1])
    ]


MAP_ERROR_STEPS = 200


def to_json(results: dict, p: int, perturbation: Perturbation, schedule, plan: SeedPlan, run_path) -> dict:
    """The ``scripts/adapt.py --json`` object for perturbation index ``p``."""
    phases = np.asarray(schedule.phases)
    agents = {}
    for name, out in results.items():
        J = np.asarray(out.blocks.J[p], np.float64)  # [S, B, 8]
        entry: dict[str, Any] = {ph: _blocks_json(J[:, phases == ph]) for ph in ("exposure", "washout", "reexposure")}
        entry["baseline"] = _blocks_json(J[:, phases == "baseline"])
        sw = np.asarray(out.switch.J[p], np.float64)  # [S, 8]
        entry["switch"] = {"J": float(sw.mean()), "J_per_target": sw.mean(0).tolist(), "J_seeds": sw.mean(-1).tolist()}
        agents[name] = entry
    J0 = float(np.asarray(results["none"].blocks.J[p], np.float64)[:, phases == "baseline"].mean())
    estimator = next((n for n in ("map", "adaptive_lqr") if n in results), None)
    map_error = []
    if estimator is not None:
        first = int(np.flatnonzero(phases == "exposure")[0])
        err = np.asarray(results[estimator].blocks.map_error[p][:, first], np.float64)  # [S, 8, T]
        map_error = err.reshape(err.shape[0], -1)[:, :MAP_ERROR_STEPS].mean(0).tolist()
    return {
        "perturbation": {"gamma": perturbation.gamma, "action_map": [list(r) for r in perturbation.action_map]},
        "J0": J0,
        "agents": agents,
        "map_error": map_error,
        "map_error_agent": estimator,
        "switch_step": schedule.switch_step,
        "seeds": {"count": plan.count, "kind": plan.kind, "training_seeds": plan.training_seeds, "noise_seed": None},
        "run": str(run_path),
    }
