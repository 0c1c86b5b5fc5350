"""Model-free baselines: rejax's SAC and PPO, configured (not rewritten), on ``PlaneGymnax``.

Training episodes are the paper's (``plane.reset`` with the task's ``EnvParams``), with stationary
or moving targets (``TrainConfig(targets=...).env_params()``). Both variants and all seeds are
one vmapped, jitted program (``jax.vmap`` over rows ``[variant, seed]`` of ``algo.train``). At
every checkpoint rejax's eval callback plays the deterministic policy on the paper's 8-target
task (``evaluate_both``, stationary and moving) with seed ``s``'s evaluation key of the paper's
agent (``jaxtp.evaluate.evaluation_key``), so each seed sees exactly the episodes and noise that
the paper's agent and the LQR of seed ``s`` see.

Hyperparameters (``config_of``): ``"published"`` is rejax's published, tuned config for Brax
``reacher`` (the closest reaching task; ``configs/brax/reacher.yaml`` in the rejax repository),
unchanged. ``"task"`` (the default) is that config with ``TASK_OVERRIDES``, ours: for SAC a
discount of 0.99 (horizon 100 steps = 2 s, against 20 steps = 0.4 s at 0.95, while a control
reaches the position three steps later and the LQR settles in ~1 s), rewards scaled by 100
(per-step rewards are ``dt * distance`` ~ 0.01, drowned by the entropy bonus otherwise), and 8
gradient steps of 256 transitions per 32 environment steps (update-to-data ratio 1/4, so 3 M
steps fit in about an hour here). Measured (docs/rl-baselines): with the published config SAC
does not beat the random policy at 300 k steps. PPO learns with the published config, so its
"task" config is that.
SAC is ``jaxtp.baselines.rl_sac.SAC``: rejax's SAC with a uniform (with-replacement) sampler.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import rejax

from jaxtp.baselines import rl_sac
from jaxtp.baselines.rl_policy import controller, controller_params
from jaxtp.config import preset
from jaxtp.envs.gymnax_env import PlaneGymnax, PlaneGymnaxParams
from jaxtp.evaluate import evaluate_both, evaluation_key_of_root

ALGOS = ("sac", "ppo")
VARIANTS = ("stationary", "moving")  # training targets; J_<variant> is reported for each
CURVE_POINTS = 30  # evaluations along training (besides the one before it)

CONFIGS = {
    "sac": dict(
        agent_kwargs={"activation": "tanh"},
        num_envs=128,
        buffer_size=1_000_000,
        fill_buffer=10_000,
        batch_size=512,
        learning_rate=0.0004617429169256732,
        num_epochs=128,
        gamma=0.95,
        polyak=0.99,
        normalize_observations=True,
    ),
    "ppo": dict(
        agent_kwargs={"activation": "tanh"},
        num_envs=128,
        num_steps=128,
        num_epochs=8,
        num_minibatches=64,
        learning_rate=0.00027520696850790545,
        max_grad_norm=0.1,
        gamma=0.95,
        gae_lambda=0.95,
        clip_eps=0.2,
        ent_coef=0.01,
        vf_coef=0.5,
        normalize_observations=True,
    ),
}

TASK_OVERRIDES: dict[str, dict] = {
    "sac": dict(gamma=0.99, reward_scale=100.0, num_envs=32, num_epochs=8, batch_size=256),
    "ppo": {},
}
CONFIG_NAMES = ("task", "published")

ALGO_CLASSES: dict[str, type[rejax.SAC] | type[rejax.PPO]] = {"sac": rl_sac.SAC, "ppo": rejax.PPO}
ENV_KEYS = ("reward_scale",)  # overrides that are fields of PlaneGymnaxParams, not of the algorithm


def config_of(name: str, config: str = "task", **overrides) -> dict:
    """The full config of ``name``: ``CONFIGS[name]``, then ``TASK_OVERRIDES[name]`` when ``config``
    is ``"task"``, then ``overrides`` (rejax fields of the algorithm, or ``ENV_KEYS``)."""
    check_algo(name)
    if config not in CONFIG_NAMES:
        raise ValueError(f"unknown config {config!r}; choose one of {', '.join(CONFIG_NAMES)}")
    fields = {f.name for f in dataclasses.fields(ALGO_CLASSES[name])} | set(ENV_KEYS)
    bad = sorted(set(overrides) - fields)
    if bad:
        raise ValueError(f"unknown {name} setting {bad[0]!r}; rejax's {name.upper()} has no such field")
    return {**CONFIGS[name], **(TASK_OVERRIDES[name] if config == "task" else {}), **overrides}


def eval_key(seed: int) -> jax.Array:
    """The evaluation key of the paper's agent trained with ``--seed seed``."""
    return evaluation_key_of_root(jax.random.PRNGKey(seed))


def env_params(targets: str, reward_scale: float = 1.0) -> PlaneGymnaxParams:
    """The paper's training task (Table 3) with ``targets`` in ``VARIANTS``."""
    return PlaneGymnaxParams(env=preset("paper", targets=targets).env_params(), reward_scale=reward_scale)


def eval_env_params():
    """The 8-target evaluation task (the training config's noise, gamma = 0)."""
    return preset("paper").env_params().replace(rotation_deg=0.0)


def iteration_steps(name: str, config: dict) -> int:
    """Environment steps of one rejax training iteration."""
    return config["num_envs"] * (config["num_steps"] if name == "ppo" else 1)


def check_algo(name: str) -> str:
    if name not in ALGOS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(ALGOS)}")
    return name


def run_config(name: str, steps: int, config: str = "task", **overrides) -> dict:
    """``config_of`` as a run of ``steps`` steps uses it: SAC's buffer holds at most the run's
    transitions (``buffer_size`` bounded by ``max(steps, batch_size, num_envs)``)."""
    check_algo(name)
    if not isinstance(steps, int) or steps <= 0:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    cfg = config_of(name, config, **overrides)
    if name == "sac":
        cfg["buffer_size"] = min(cfg["buffer_size"], max(steps, cfg["batch_size"], cfg["num_envs"]))
    return cfg


def make_algo(
    name: str, steps: int, points: int = CURVE_POINTS, config: str = "task", **overrides
) -> rejax.SAC | rejax.PPO:
    """A rejax ``SAC``/``PPO`` on ``PlaneGymnax`` (stationary targets) for about ``steps`` steps.

    ``config`` and ``overrides`` as in ``config_of``, bounded by ``run_config``. Evaluations come
    every whole number of iterations, so the run takes ``ceil(steps / eval_freq) * eval_freq`` steps."""
    cfg = run_config(name, steps, config, **overrides)
    env_kw = {k: cfg.pop(k) for k in ENV_KEYS if k in cfg}
    it = iteration_steps(name, cfg)
    eval_freq = it * max(1, round(steps / (points * it)))
    return ALGO_CLASSES[name].create(
        env=PlaneGymnax(),
        env_params=env_params("stationary", **env_kw),
        total_timesteps=steps,
        eval_freq=eval_freq,
        **cfg,
    )


def train(
    name: str,
    steps: int,
    seeds: int,
    variants=VARIANTS,
    config: str = "task",
    points: int = CURVE_POINTS,
    **overrides,
) -> dict:
    """Train ``seeds`` seeds of ``name`` on each training variant; J along training.

    ``config`` and ``overrides`` as in ``config_of``; the result's ``"config"`` is the full one.
    ``points``: evaluations along training (besides the one before it).

    Returns ``{"algo", "steps" (played), "seeds", "variants", "curve_step" [P],
    "curve_J_stationary" [V, S, P], "curve_J_moving" [V, S, P], "J_stationary" [S],
    "J_moving" [S], "wall_s"}`` (numpy); ``J_<v>`` is the final J of the agents trained on ``v``
    targets, on the same targets (missing when ``v`` is not in ``variants``)."""
    if not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds must be a positive integer, got {seeds!r}")
    for v in variants:
        if v not in VARIANTS:
            raise ValueError(f"unknown training targets {v!r}; choose from {', '.join(VARIANTS)}")
    base = make_algo(name, steps, points, config=config, **overrides)
    ctrl, ev_env = controller(base), eval_env_params()
    fractions = jnp.asarray([env_params(v).env.moving_fraction for v in variants], jnp.float32)

    def row(train_key, ev_key, moving_fraction):
        def callback(algo, ts, rng):
            res = evaluate_both(ev_key, ctrl, controller_params(algo, ts), ev_env)
            return {
                "step": jnp.asarray(ts.global_step),
                "J_stationary": res["stationary"].J,
                "J_moving": res["moving"].J,
            }

        params = base.env_params.replace(env=base.env_params.env.replace(moving_fraction=moving_fraction))
        _, curve = base.replace(env_params=params, eval_callback=callback).train(train_key)
        return curve

    n_v = len(variants)
    train_keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(s), v) for v in range(n_v) for s in range(seeds)])
    ev_keys = jnp.stack([eval_key(s) for _ in range(n_v) for s in range(seeds)])
    rows = jnp.repeat(fractions, seeds)
    t0 = time.time()
    curve = jax.device_get(jax.jit(jax.vmap(row))(train_keys, ev_keys, rows))
    wall = time.time() - t0
    shape = (n_v, seeds, -1)
    out = {
        "algo": name,
        "steps": int(np.asarray(curve["step"])[0, -1]),
        "seeds": seeds,
        "variants": tuple(variants),
        "curve_step": np.asarray(curve["step"])[0],
        "curve_J_stationary": np.asarray(curve["J_stationary"]).reshape(shape),
        "curve_J_moving": np.asarray(curve["J_moving"]).reshape(shape),
        "wall_s": wall,
        "config": {"name": config, **run_config(name, steps, config, **overrides)},
    }
    for i, v in enumerate(variants):
        out[f"J_{v}"] = out[f"curve_J_{v}"][i, :, -1]
    return out


def curve_rows(result: dict) -> list[dict]:
    """CSV rows ``algo, train_targets, seed, step, J_stationary, J_moving`` of ``train``'s result."""
    rows = []
    for i, v in enumerate(result["variants"]):
        for s in range(result["seeds"]):
            for p, step in enumerate(result["curve_step"]):
                rows.append(
                    {
                        "algo": result["algo"],
                        "train_targets": v,
                        "seed": s,
                        "step": int(step),
                        "J_stationary": float(result["curve_J_stationary"][i, s, p]),
                        "J_moving": float(result["curve_J_moving"][i, s, p]),
                    }
                )
    return rows


CURVE_FIELDS = ("algo", "train_targets", "seed", "step", "J_stationary", "J_moving")


def summary(result: dict) -> dict:
    """``{"algo", "steps", "seeds", "J_stationary": [S], "J_moving": [S], "wall_s"}`` (JSON-ready)."""
    return {
        "algo": result["algo"],
        "steps": int(result["steps"]),
        "seeds": int(result["seeds"]),
        **{f"J_{v}": [float(j) for j in result[f"J_{v}"]] for v in result["variants"]},
        "wall_s": float(result["wall_s"]),
    }


def save_result(out: Path, result: dict) -> Path:
    """``out/curve.csv`` (``CURVE_FIELDS``, one row per variant, seed and evaluation),
    ``out/result.json`` (``summary``) and ``out/config.json`` (the full config); returns ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "curve.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
        w.writeheader()
        w.writerows(curve_rows(result))
    (out / "result.json").write_text(json.dumps(summary(result), indent=2) + "\n")
    if "config" in result:
        (out / "config.json").write_text(json.dumps(result["config"], indent=2, default=str) + "\n")
    return out
