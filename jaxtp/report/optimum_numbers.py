"""The report's references below the controllers: the open-loop optimum of J bracketed by a certified
lower bound and an achieved J (``jaxtp.baselines.optimum``), and the perfect-model receding-horizon
planner (``jaxtp.baselines.receding_horizon``), on a grid of rotations.

The grid is ``-180..180`` in ``bound_gamma_step`` steps plus 0 and the perturbation angle (only those
two when the step is 0; the tiny preset only 0): each angle costs 16 linear programs (about 0.5 s each here) and two
closed-loop planner runs, so the grid is coarser than the controllers' sweep.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from jaxtp.baselines import optimum, receding_horizon
from jaxtp.envs import plane

CONDITIONS = ("stationary", "moving")


@dataclasses.dataclass
class OptimumNumbers:
    """Every array ``[B, 8]`` per condition, ``B = len(gammas)``."""

    gammas: np.ndarray  # [B] float32
    lower_bound: dict  # certified
    achieved: dict
    rh_noisy: dict  # receding horizon with the task's noise (the evaluation key)
    rh_noise_free: dict
    realizable: dict  # [B] number of LP solutions of 8 produced by controls
    wall_above_lp: dict  # [B] number of episodes whose wall bound exceeds the LP bound
    solve_s: float
    rh_s: float

    def index(self, gamma: float) -> int:
        idx = np.flatnonzero(np.isclose(self.gammas, gamma))
        if idx.size == 0:
            raise KeyError(f"gamma {gamma} is not on the bound's grid")
        return int(idx[0])

    def mean(self, field: str, gamma: float) -> dict[str, float]:
        """``{"stationary": J, "moving": J}``: mean over the targets of ``field`` at ``gamma``."""
        i = self.index(gamma)
        return {c: float(np.mean(getattr(self, field)[c][i])) for c in CONDITIONS}

    def sweep(self, field: str) -> dict:
        """``field`` in ``gamma_sweep``'s layout ``{"stationary": [B, 8], "moving": [B, 8]}``."""
        return {c: np.asarray(getattr(self, field)[c]) for c in CONDITIONS}


def bound_gammas(step: float, extra=()) -> np.ndarray:
    """``-180..180`` in ``step`` degrees (none for 0), 0 and the ``extra`` angles; sorted float32 ``[B]``."""
    grid = [0.0, *map(float, extra)]
    if step > 0:
        grid += list(np.linspace(-180.0, 180.0, int(round(360.0 / step)) + 1))
    return np.asarray(sorted(set(np.round(grid, 6).tolist())), np.float32)


def compute_optimum(
    env: plane.EnvParams, key, gammas, refine_steps: int, rh_iters: int, noise_free_at=(0.0,)
) -> OptimumNumbers:
    """The bracket and the planner (with ``env``'s noise) at every angle of ``gammas [B]``; the noise-free
    planner only at the angles ``noise_free_at`` (NaN elsewhere: it is the costly part)."""
    out = {
        f: {c: [] for c in CONDITIONS}
        for f in ("lower_bound", "achieved", "rh_noisy", "rh_noise_free", "realizable", "wall_above_lp")
    }
    solve_s = rh_s = 0.0
    for g in np.asarray(gammas, np.float64):
        at = env.replace(rotation_deg=float(g))
        t0 = time.time()
        res = optimum.solve_eval_task(at, refine_steps=refine_steps)
        t1 = time.time()
        noisy = receding_horizon.receding_horizon_eval(at, key=key, noise=True, n_iter=rh_iters)
        if np.any(np.isclose(g, noise_free_at)):
            clean = receding_horizon.receding_horizon_eval(at, noise=False, n_iter=rh_iters)
        else:
            clean = {c: np.full(8, np.nan) for c in CONDITIONS}
        solve_s, rh_s = solve_s + t1 - t0, rh_s + time.time() - t1
        for c in CONDITIONS:
            out["lower_bound"][c].append(res[c].lower_bound)
            out["achieved"][c].append(res[c].achieved)
            out["rh_noisy"][c].append(noisy[c])
            out["rh_noise_free"][c].append(clean[c])
            out["realizable"][c].append(int(np.sum(res[c].realizable)))
            out["wall_above_lp"][c].append(int(np.sum(res[c].wall_bound > res[c].lp_bound)))
    arrays = {f: {c: np.asarray(v[c]) for c in CONDITIONS} for f, v in out.items()}
    return OptimumNumbers(gammas=np.asarray(gammas, np.float32), solve_s=solve_s, rh_s=rh_s, **arrays)
