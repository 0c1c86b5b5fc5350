"""Why a controller is (not) robust to the control rotation γ (issue 12 item 4), per seed of a
saved run and for the LQR on the same episodes.

For every seed of a run (vmapped over the seed axis of its final state) and for the LQR:

- the **gain** ``du/dy`` (``jaxtp.stability``) at the 8 evaluation targets (the point at rest on
  its target) and at every step of the 8 stationary evaluation episodes at γ = 0, summarized as
  ``k_x``, ``k_v`` (restoring position and velocity gain; the LQR's 3.16 and 1.50) and their twist;
- the **stability margin** of the linearized closed loop with the three-step delay, ``[lo, hi]``
  degrees, at the targets (of the mean gain over the 8) and its median along the episodes;
- how often the action **saturates** (``|u_i| >= 0.99 u_max``) in the stationary episodes at
  each rotation of ``SATURATION_GAMMAS``;
- **J(γ)** of the stationary episodes on ``gammas`` and the rotations on each side at which J
  first reaches ``FAIL_RATIO`` × J(0) (linearly interpolated; ``±180`` when it never does).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxtp import evaluate as ev
from jaxtp import stability as st
from jaxtp.baselines.lqr import LQRController
from jaxtp.controller import Controller
from jaxtp.envs import plane
from jaxtp.run import checkpoint as ckpt
from jaxtp.run.files import load_config
from jaxtp.run.reader import load_run
from jaxtp.train import initial_state
from jaxtp.validation import ConfigError

SATURATION_GAMMAS = (-60.0, -30.0, 0.0, 30.0, 60.0)
DEFAULT_GAMMAS = tuple(float(g) for g in range(-90, 91, 5))
FAIL_RATIO = 2.0
TRAJECTORY_STEP_DEG = 1.0  # grid of the margins along episodes (1600 linearizations per seed)


def _target_obs(env_params: plane.EnvParams) -> jax.Array:
    """``[8, 4]`` the stationary evaluation targets as observations at rest (position = target,
    v = 0); also their target vectors ``[p, 0]``."""
    states = ev.eval_states(False)
    return jax.vmap(plane.target_vector, in_axes=(0, None))(states, env_params)


def fail_angles(gammas: np.ndarray, J: np.ndarray, ratio: float = FAIL_RATIO) -> tuple[float, float]:
    """``(lo, hi)``: the rotations below and above 0 at which ``J [G]`` (on ascending ``gammas [G]``,
    which contain 0) first reaches ``ratio * J(0)``, interpolated linearly; ``∓180`` if never."""
    gammas, J = np.asarray(gammas, float), np.asarray(J, float)
    i0 = int(np.flatnonzero(gammas == 0.0)[0])
    level = ratio * J[i0]

    def side(idx):
        prev = i0
        for i in idx:
            if J[i] >= level:
                f = (level - J[prev]) / (J[i] - J[prev])
                return float(gammas[prev] + f * (gammas[i] - gammas[prev]))
            prev = i
        return float(np.sign(gammas[idx[0]]) * 180.0) if len(idx) else 0.0

    return side(list(range(i0 - 1, -1, -1))), side(list(range(i0 + 1, len(gammas))))


@functools.partial(jax.jit, static_argnames=("controller",))
def controller_figures(key, controller: Controller, params: Any, env_params: plane.EnvParams, gammas_deg):
    """Every figure of one deterministic controller (one seed): a dict of arrays (module docstring)."""
    env0 = env_params.replace(rotation_deg=0.0)
    obs_t = _target_obs(env0)
    targets = obs_t  # a stationary target vector is [p, 0]
    gains_t = jax.vmap(lambda o, g: st.controller_gain(controller, params, o, g))(obs_t, targets)  # [8, 2, 4]
    mean_gain = gains_t.mean(0)
    # One vmapped set of stationary episodes: gamma = 0 (the trajectories), the saturation
    # rotations and the sweep, all with the same key (so the same noise as ev.gamma_sweep).
    n_sat = len(SATURATION_GAMMAS)
    rotations = jnp.concatenate([jnp.zeros((1,)), jnp.asarray(SATURATION_GAMMAS), jnp.asarray(gammas_deg, jnp.float32)])
    runs = jax.vmap(lambda g: ev.evaluate(key, controller, params, env0.replace(rotation_deg=g), False))(rotations)
    traj = jax.tree.map(lambda a: a[0], runs.traj)  # leaves [8, T(+1), ...] at gamma = 0
    obs, tgt = traj.obs[:, :-1], traj.target[:, :-1]  # [8, T, 4]
    gains_tr = jax.vmap(jax.vmap(lambda o, g: st.controller_gain(controller, params, o, g)))(obs, tgt)
    flat = gains_tr.reshape(-1, 2, 4)
    margins_tr = jax.vmap(lambda g: st.stability_margin(g, env0, TRAJECTORY_STEP_DEG))(flat)  # [8T, 2]
    saturation = st.saturation_fraction(runs.traj.action[1 : 1 + n_sat], env0.u_max).mean(-1)  # [n_sat]
    sweep = runs.J[1 + n_sat :]  # [G] mean over the 8 targets
    return {
        "gain_targets": st.gain_summary(gains_t),  # each [8]
        "gain_trajectory": st.gain_summary(flat),  # each [8T]
        "margin_targets": st.stability_margin(mean_gain, env0),  # [2]
        "margin_trajectory_median": jnp.median(margins_tr, axis=0),  # [2]
        "radius_at_0": st.spectral_radius(mean_gain, env0),
        "action_at_targets": jnp.linalg.norm(
            jax.vmap(lambda o: controller.act(params, controller.init_carry(params), o, o, key)[0])(obs_t), axis=-1
        ).mean(),
        "saturation": saturation,  # [len(SATURATION_GAMMAS)]
        "J_gamma": sweep,
    }


def _summarize(raw: dict, gammas: np.ndarray) -> dict:
    """One controller's JSON-ready numbers from ``controller_figures``'s arrays (one seed)."""
    out: dict[str, Any] = {}
    for where in ("targets", "trajectory"):
        for k, v in raw[f"gain_{where}"].items():
            out[f"{k}_{where}"] = float(np.mean(v))
    out["margin_targets"] = [float(x) for x in raw["margin_targets"]]
    out["margin_trajectory_median"] = [float(x) for x in raw["margin_trajectory_median"]]
    out["radius_at_0"] = float(raw["radius_at_0"])
    out["action_at_targets"] = float(raw["action_at_targets"])
    out["saturation"] = {f"{g:g}": float(s) for g, s in zip(SATURATION_GAMMAS, raw["saturation"])}
    J = np.asarray(raw["J_gamma"], float)
    out["J_gamma"] = J.tolist()
    i0 = int(np.flatnonzero(gammas == 0.0)[0])
    out["J0"] = float(J[i0])
    for g in (30.0, 60.0):
        if g in gammas and -g in gammas:
            pair = [J[np.flatnonzero(gammas == s * g)[0]] for s in (-1, 1)]
            out[f"J_ratio_{g:g}"] = float(np.mean(pair) / J[i0])
    out["fail_angles"] = list(fail_angles(gammas, J))
    return out


def check_gammas(gammas) -> np.ndarray:
    g = np.asarray(sorted(float(x) for x in gammas), np.float32)
    if 0.0 not in g or len(set(g.tolist())) != len(g):
        raise ValueError(f"the rotations must be distinct and include 0, got {g.tolist()}")
    return g


def load_state(run_dir, iteration: int | None = None):
    """``(config, seeds, state with a leading seed axis, iteration)`` of a saved run (the iteration
    its checkpoint's manifest names): its newest valid state,
    or the checkpoint (or ``snapshots/`` entry) of ``iteration``; ``ConfigError`` naming the
    iterations kept when there is none of that iteration."""
    if iteration is None:
        saved = load_run(Path(run_dir))
        cfg, S, state = saved.config, saved.seeds, saved.state
        iteration = int(ckpt.verify(saved.checkpoint)["iteration"])
    else:
        cfg, S = load_config(Path(run_dir))
        found = {}
        for folder in (Path(run_dir) / "checkpoints", Path(run_dir) / "snapshots"):
            for path in ckpt.list_checkpoints(folder):
                try:
                    found[int(ckpt.verify(path)["iteration"])] = path
                except ckpt.CheckpointError:
                    continue
        if iteration not in found:
            raise ConfigError(f"{run_dir} keeps no checkpoint of iteration {iteration} (kept: {sorted(found)})")
        state, _ = ckpt.restore(found[iteration], initial_state(cfg, S if S > 1 else 0))
    return cfg, S, (state if S > 1 else jax.tree.map(lambda a: np.asarray(a)[None], state)), iteration


def analyze_run(run_dir, gammas=DEFAULT_GAMMAS, iteration: int | None = None) -> dict:
    """``{"run", "iteration", "seeds", "gammas", "per_seed": [figures per seed], "lqr": figures}``
    for every seed of a saved run (``load_state``; each seed with its own evaluation noise); the
    LQR plays the first seed's episodes."""
    g = check_gammas(gammas)
    cfg, S, state, iteration = load_state(run_dir, iteration)
    env = cfg.env_params()
    keys = jax.vmap(ev.evaluation_key_of_root)(state.key)  # [S, 2]
    ctrl = ev.policy_controller(cfg, deterministic=True)
    raw = jax.device_get(
        jax.vmap(lambda k, p: controller_figures(k, ctrl, p, env, jnp.asarray(g)))(keys, state.policy_params)
    )
    per_seed = [_summarize(jax.tree.map(lambda a, i=i: a[i], raw), g) for i in range(S)]
    lqr = jax.device_get(controller_figures(keys[0], LQRController(cfg.u_max), LQRController.params(cfg.kappa), env, g))
    return {
        "run": str(run_dir),
        "iteration": iteration,
        "seeds": [cfg.seed + i for i in range(S)],
        "gammas": g.tolist(),
        "per_seed": per_seed,
        "lqr": _summarize(lqr, g),
    }
