"""A certified lower bound on J for the episodes that touch the position wall (class B of lp_bound).

Class B: the position clip is active at some step ``tau >= 2`` (``x_tau,i = sigma * x_max`` for a
component ``i`` and a side ``sigma``). Two facts hold for EVERY episode of the true dynamics:

* **Reach box.** Each component is a monotone system (``clip(x + dt v)`` and ``clip(v + dt a)`` grow
  with ``x``, ``v``, ``a``) with ``|a_i| <= a_max``, so ``x_t`` lies in the box ``[lo_t, hi_t]``
  obtained by pushing every component at ``±a_max`` from the start (``a_0`` is the start state's).
  Hence ``|x_t - g_t| >= E_t = dist(g_t, box_t)``.
* **Speed.** ``|x_{t+1,i} - x_{t,i}| <= dt |v_{t,i}| <= dt v_max`` (the clip is 1-Lipschitz and
  ``x_t`` is in the box), so ``|x_t - g_t| >= |sigma x_max - g_{t,i}| - |t - tau| dt v_max``.

So a class-B episode touching at ``(tau, i, sigma)`` has ``J >= dt sum_t max(E_t, that, 0)``; the
minimum over the ``(tau, i, sigma)`` the reach box allows (``hi_tau,i = x_max`` for ``sigma = +1``)
bounds all of class B. Together with the LP (class A), ``min(LP bound, this)`` bounds every episode.
"""

from __future__ import annotations

import numpy as np


def reach_box(x0, v0, a0, dt, x_max, v_max, a_max, T: int) -> tuple[np.ndarray, np.ndarray]:
    """``(lo [T+1, 2], hi [T+1, 2])``: every reachable ``x_t`` (``t = 0..T``) lies in ``[lo_t, hi_t]``."""
    out = []
    for sign in (-1.0, 1.0):
        x, v, a = (sign * np.asarray(z, np.float64) for z in (x0, v0, a0))
        xs = [x]
        for _ in range(T):
            x, v, a = np.clip(x + dt * v, -x_max, x_max), np.clip(v + dt * a, -v_max, v_max), np.full(2, a_max)
            xs.append(x)
        out.append(sign * np.stack(xs))
    return out[0], out[1]


def box_distance(g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Euclidean distance from points ``g [..., 2]`` to the boxes ``[lo, hi]``; shape ``[...]``."""
    gap = np.maximum(np.maximum(lo - g, g - hi), 0.0)
    return np.linalg.norm(gap, axis=-1)


def wall_touch_bound(x0, v0, a0, g, dt, x_max, v_max, a_max) -> tuple[float, np.ndarray]:
    """``(bound, E [T])``: the class-B bound (``inf`` when no wall can be reached) for targets
    ``g [T, 2]`` (``g_1..g_T``), and the reach-box distances ``E_t`` (``dt * sum E`` bounds every episode)."""
    g = np.asarray(g, np.float64)
    T = g.shape[0]
    lo, hi = reach_box(x0, v0, a0, dt, x_max, v_max, a_max, T)
    E = box_distance(g, lo[1:], hi[1:])  # [T] for t = 1..T
    t = np.arange(1, T + 1)
    taus = np.arange(2, T + 1)
    lag = np.abs(t[None, :] - taus[:, None]) * dt * v_max  # [tau, t]
    best = np.inf
    for i in range(2):
        for sigma, edge in ((1.0, hi), (-1.0, lo)):
            ok = sigma * edge[taus, i] >= x_max
            if not ok.any():
                continue
            tri = np.abs(sigma * x_max - g[:, i])[None, :] - lag  # [tau, t]
            cost = dt * np.maximum(tri, E[None, :]).clip(min=0.0).sum(-1)
            best = min(best, float(cost[ok].min()))
    return best, E
