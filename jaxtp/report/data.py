"""Every number the report shows, computed from the two runs: evaluations of the early and the
final policies (gamma 0 and the perturbation angle), auto-regressive predictions, gamma sweeps
of both models and the LQR, the open-loop optimum (certified bound and achieved J) and the
perfect-model receding-horizon planner (``jaxtp.report.optimum_numbers``), and the LQR's state evolution.

Every learned model's number is computed for every seed of its run, in one program vmapped over
the seed axis of the checkpoint's parameters. Evaluations use each seed's evaluation key and noise
(``jaxtp.evaluate.evaluation_key``), so seed ``s``'s final J here equals the last row of seed ``s``
in the run's ``metrics.csv``. The LQR does not depend on the seed (up to evaluation noise): it is
evaluated once, with the key of the stationary run's first seed.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import numpy as np

from jaxtp import evaluate as ev
from jaxtp.baselines import receding_horizon
from jaxtp.baselines.lqr import LQRController
from jaxtp.envs import plane
from jaxtp.report.lqr_states import LQRStates, lqr_state_evolution
from jaxtp.report.optimum_numbers import OptimumNumbers, bound_gammas, compute_optimum
from jaxtp.report.predictions import ARPrediction, ar_prediction
from jaxtp.report.runs_view import RunView
from jaxtp.validation import ConfigError


@dataclasses.dataclass(frozen=True)
class Settings:
    """What the report computes beyond the runs themselves."""

    gamma_step: float = 15.0  # the gamma sweep's grid, -180 .. 180
    perturb_gamma: float = 60.0  # the perturbation of the prediction and trajectory figures
    bound_gamma_step: float = 45.0  # the optimum's grid (0 = only gamma 0 and perturb_gamma)
    bound_at_perturb: bool = True  # the optimum also at perturb_gamma (False with step 0: gamma 0 only)
    refine_steps: int = 0  # Adam steps refining the LP's plans (measured: never below the LP's own J)
    rh_iters: int = receding_horizon.N_ITER  # planner iterations per step of the receding-horizon reference
    example_target: int = 1  # the episode (target index) shown in the prediction figure
    tail_fraction: float = 0.1  # prediction MSE claims average the last tenth of the iterations
    gif_stride: int = 4  # animate every 4th step

    def validate(self) -> "Settings":
        if not (self.gamma_step > 0 and 60.0 % self.gamma_step == 0):  # the claims read ±60° and ±120°
            raise ConfigError(f"gamma step must divide 60 degrees, got {self.gamma_step!r}")
        if not (self.bound_gamma_step == 0 or (self.bound_gamma_step > 0 and 180.0 % self.bound_gamma_step == 0)):
            raise ConfigError(f"bound gamma step must be 0 or divide 180 degrees, got {self.bound_gamma_step!r}")
        if self.refine_steps < 0:
            raise ConfigError(f"refine steps must be >= 0, got {self.refine_steps!r}")
        if self.rh_iters < 1:
            raise ConfigError(f"receding-horizon iterations must be positive, got {self.rh_iters!r}")
        if not 0 <= self.example_target < ev.N_TARGETS:
            raise ConfigError(f"example target must be in [0, {ev.N_TARGETS}), got {self.example_target!r}")
        return self


@dataclasses.dataclass
class ModelNumbers:
    """One learned model (a training regime), every seed: evaluations ``{"stationary", "moving"}``
    of ``EvalResult``s whose leaves carry a leading seed axis (``J [S]``, ``J_per_target [S, 8]``)."""

    final: dict
    early: dict
    perturbed: dict  # the final policy at ``perturb_gamma``
    ar_final: ARPrediction  # [S] per seed
    ar_early: ARPrediction
    ar_perturbed: ARPrediction  # the final model on the episodes played at ``perturb_gamma``
    sweep: dict  # gamma_sweep per seed: {"stationary": [S, G, 8], "moving": [S, G, 8]}


@dataclasses.dataclass
class ReportData:
    settings: Settings
    views: dict[str, RunView]
    models: dict[str, ModelNumbers]
    env: plane.EnvParams  # the evaluation task at gamma = 0 (noise as in training)
    gammas: np.ndarray  # [G]
    seeds: tuple[int, ...]  # [S] the seeds of both runs (seed i of one is paired with seed i of the other)
    lqr: dict  # EvalResults without a seed axis (J [], J_per_target [8])
    lqr_perturbed: dict
    lqr_sweep: dict  # {"stationary": [G, 8], "moving": [G, 8]}
    optimum: OptimumNumbers  # certified bound, achieved J and receding horizon on the bound's grid
    lqr_states: LQRStates
    timings: dict[str, float]

    def gamma_index(self, gamma: float) -> int:
        idx = np.flatnonzero(np.isclose(self.gammas, gamma))
        if idx.size == 0:
            raise KeyError(f"gamma {gamma} is not on the sweep grid")
        return int(idx[0])


def _get(tree):
    return jax.device_get(tree)


def first_seed(tree):
    """The first seed's slice of a per-seed pytree (leaves ``[S, ...]`` -> ``[...]``): the example
    shown by the trajectory, prediction and animation figures."""
    return jax.tree.map(lambda a: a[0], tree)


@functools.partial(jax.jit, static_argnames=("controller",))
def evaluate_seeds(keys, controller, params, env_params) -> dict[str, ev.EvalResult]:
    """``evaluate_both`` for every seed: ``keys [S, 2]``, ``params`` with leaves ``[S, ...]``;
    the results' leaves gain a leading ``[S]``."""
    return jax.vmap(lambda k, p: ev.evaluate_both(k, controller, p, env_params))(keys, params)


@functools.partial(jax.jit, static_argnames=("controller",))
def gamma_sweep_seeds(keys, controller, params, env_params, gammas_deg) -> dict[str, jax.Array]:
    """``gamma_sweep`` for every seed: ``{"stationary": [S, G, 8], "moving": [S, G, 8]}``."""
    return jax.vmap(lambda k, p: ev.gamma_sweep(k, controller, p, env_params, gammas_deg))(keys, params)


def _model_numbers(view: RunView, gammas, settings: Settings) -> ModelNumbers:
    cfg = view.config
    env = cfg.env_params().replace(rotation_deg=0.0)
    keys = jax.vmap(ev.evaluation_key_of_root)(view.final_state.key)  # [S, 2]: each seed's own noise
    ctrl = ev.policy_controller(cfg, deterministic=True)
    final_p, early_p = view.final_state.policy_params, view.early_state.policy_params
    final = _get(evaluate_seeds(keys, ctrl, final_p, env))
    early = _get(evaluate_seeds(keys, ctrl, early_p, env))
    perturbed = _get(evaluate_seeds(keys, ctrl, final_p, env.replace(rotation_deg=settings.perturb_gamma)))
    return ModelNumbers(
        final=final,
        early=early,
        perturbed=perturbed,
        ar_final=ar_prediction(cfg, view.final_state.transition_params, final),
        ar_early=ar_prediction(cfg, view.early_state.transition_params, early),
        ar_perturbed=ar_prediction(cfg, view.final_state.transition_params, perturbed),
        sweep=_get(gamma_sweep_seeds(keys, ctrl, final_p, env, gammas)),
    )


def compute(views: dict[str, RunView], settings: Settings) -> ReportData:
    """All the report's numbers (numpy leaves)."""
    settings.validate()
    timings: dict[str, float] = {}
    gammas = np.asarray(ev.sweep_gammas(settings.gamma_step), np.float32)
    models = {}
    for name, view in views.items():
        t0 = time.time()
        models[name] = _model_numbers(view, gammas, settings)
        timings[f"evaluate_{name}_s"] = time.time() - t0

    t0 = time.time()
    base = views["stationary"]
    env = base.config.env_params().replace(rotation_deg=0.0)
    key = ev.evaluation_key(first_seed(base.final_state))
    lqr_ctrl, K = LQRController(float(env.u_max)), LQRController.params(float(env.kappa))
    lqr = _get(ev.evaluate_both(key, lqr_ctrl, K, env))
    lqr_perturbed = _get(ev.evaluate_both(key, lqr_ctrl, K, env.replace(rotation_deg=settings.perturb_gamma)))
    lqr_sweep = _get(ev.gamma_sweep(key, lqr_ctrl, K, env, gammas))
    states = lqr_state_evolution(env)
    timings["lqr_s"] = time.time() - t0

    extra = (settings.perturb_gamma,) if settings.bound_at_perturb else ()
    opt = compute_optimum(
        env,
        key,
        bound_gammas(settings.bound_gamma_step, extra),
        settings.refine_steps,
        settings.rh_iters,
        noise_free_at=(0.0, *extra),
    )
    timings["optimum_bound_s"], timings["receding_horizon_s"] = opt.solve_s, opt.rh_s
    return ReportData(
        settings=settings,
        views=views,
        models=models,
        env=env,
        gammas=gammas,
        seeds=base.seeds,
        lqr=lqr,
        lqr_perturbed=lqr_perturbed,
        lqr_sweep=lqr_sweep,
        optimum=opt,
        lqr_states=states,
        timings=timings,
    )
