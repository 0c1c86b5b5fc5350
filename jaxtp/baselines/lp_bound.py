"""One episode's open-loop optimum of J as a linear program (HiGHS), with a certified lower bound.

The problem: ``min over u_0..u_{T-1} in the control box of dt * sum_{t=1..T} |x_t - g_t|`` for the
noise-free dynamics of ``jaxtp.envs.plane`` (old values on the right)::

    x_{t+1} = clip(x_t + dt v_t, ±x_max),  v_{t+1} = clip(v_t + dt a_t, ±v_max),  a_{t+1} = f(u_t) in S

(``S``: ``jaxtp.baselines.accel_set``). ``x_1``, ``v_1`` are fixed by the start state.

**The LP** (variables ``x_t, v_t`` for ``t = 1..T``, effective accelerations ``e_t`` for ``t < T``,
norm bounds ``s_t``)::

    min dt * sum s_t   s.t.  x_{t+1} = x_t + dt v_t,  v_{t+1} = v_t + dt e_t,  e_t in conv(S'),
                             |x_t| <= x_max,  |v_t| <= v_max,  s_t >= <d, x_t - g_t> for every cut d

It is a relaxation of the class **A** of episodes in which the position clip is never active
(``x_t + dt v_t`` stays in the box): for such an episode, ``e_t = (v_{t+1} - v_t) / dt`` lies in the
componentwise shrink ``S'`` of ``S`` (the velocity clip only moves a component towards 0, fact 3 of
accel_set), and ``|x - g| >= <d, x - g>`` for every unit ``d``. So the LP optimum is ``<=`` every
class-A J, for ANY set of cuts. Episodes outside class A are bounded by ``wall_bound``.

**Certified value.** We do not trust the solver's objective: from HiGHS's dual values ``y`` we
compute the weak-duality bound ``b^T y + sum_i min(r_i l_i, r_i u_i)`` with the reduced costs
``r = c - A^T y`` (every variable has finite bounds; ``s_t <= sqrt(2) x_max + |g_t|``), which is a
lower bound of the LP for any ``y`` with the right signs (float64 arithmetic).

**Cuts.** Start with ``N_DIRECTIONS`` directions; after each solve add, at every step whose norm
exceeds its ``s_t``, the cut along the solution's own error direction; stop when the solution's true
cost ``dt sum |x_t - g_t|`` is within ``rel_tol`` of the LP value.

**The check.** If every ``e_t`` of the solution is realized by a control (``accel_set.controls_for``;
where ``v_{t+1}`` sits on its wall the applied component may exceed ``e_t``), the LP solution IS an
episode of the true dynamics (in class A), so its true cost is achieved and the relaxation was tight.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from jaxtp.baselines import accel_set

N_DIRECTIONS = 8
REL_TOL = 1e-5
MAX_ROUNDS = 60


@dataclasses.dataclass(frozen=True)
class Dynamics:
    """The constants the LP needs (``a_max = kappa * u_max``)."""

    dt: float
    x_max: float
    v_max: float
    a_max: float
    u_max: float


@dataclasses.dataclass
class LPSolution:
    bound: float  # certified lower bound of the LP (weak duality), <= every class-A J
    lp_value: float  # HiGHS's objective
    cost: float  # dt * sum |x_t - g_t| at the LP solution (its true J if realizable)
    x: np.ndarray  # [T, 2] x_1..x_T
    v: np.ndarray  # [T, 2]
    e: np.ndarray  # [T-1, 2] effective accelerations e_1..e_{T-1} (absolute units)
    u: np.ndarray  # [T, 2] controls realizing e (u_t -> a_{t+1}); the last one is 0
    violation: float  # largest control-recovery violation (box units; 0 = realizable)
    rounds: int
    n_cuts: int


class _Layout:
    def __init__(self, T: int):
        self.T = T
        self.x, self.v = 0, 2 * T
        self.e = 4 * T
        self.s = 4 * T + 2 * (T - 1)
        self.n = self.s + T

    def X(self, t, i):  # t = 1..T
        return self.x + 2 * (t - 1) + i

    def V(self, t, i):
        return self.v + 2 * (t - 1) + i

    def E(self, t, i):  # t = 1..T-1
        return self.e + 2 * (t - 1) + i


def _equalities(L: _Layout, dt: float):
    rows, cols, vals = [], [], []
    r = 0
    for t in range(1, L.T):
        for i in range(2):
            for col, val in ((L.X(t + 1, i), 1.0), (L.X(t, i), -1.0), (L.V(t, i), -dt)):
                rows.append(r)
                cols.append(col)
                vals.append(val)
            r += 1
            for col, val in ((L.V(t + 1, i), 1.0), (L.V(t, i), -1.0), (L.E(t, i), -dt)):
                rows.append(r)
                cols.append(col)
                vals.append(val)
            r += 1
    return sp.csr_matrix((vals, (rows, cols)), shape=(r, L.n)), np.zeros(r)


def _polygon_rows(L: _Layout, H: np.ndarray, h: np.ndarray, a_max: float):
    # facets |e_i| <= a_max are the variables' bounds already
    keep = (np.abs(H).max(-1) < 1 - 1e-12) | (h < 1 - 1e-12)
    H, h = H[keep], h[keep]
    rows, cols, vals, rhs = [], [], [], []
    r = 0
    for t in range(1, L.T):
        for j in range(H.shape[0]):
            rows += [r, r]
            cols += [L.E(t, 0), L.E(t, 1)]
            vals += [H[j, 0], H[j, 1]]
            rhs.append(h[j] * a_max)
            r += 1
    return (rows, cols, vals), np.array(rhs)


def _cut_rows(L: _Layout, cuts: list[tuple[int, np.ndarray]], g: np.ndarray):
    rows, cols, vals, rhs = [], [], [], []
    for r, (t, d) in enumerate(cuts):
        rows += [r, r, r]
        cols += [L.X(t, 0), L.X(t, 1), L.s + t - 1]
        vals += [d[0], d[1], -1.0]
        rhs.append(float(d @ g[t - 1]))
    return (rows, cols, vals), np.array(rhs)


def _bounds(L: _Layout, dyn: Dynamics, x1, v1, g):
    lo, hi = np.empty(L.n), np.empty(L.n)
    lo[L.x : L.v], hi[L.x : L.v] = -dyn.x_max, dyn.x_max
    lo[L.v : L.e], hi[L.v : L.e] = -dyn.v_max, dyn.v_max
    lo[L.e : L.s], hi[L.e : L.s] = -dyn.a_max, dyn.a_max
    lo[L.s :], hi[L.s :] = 0.0, np.sqrt(2.0) * dyn.x_max + np.linalg.norm(g, axis=-1)
    for i in range(2):
        lo[L.X(1, i)] = hi[L.X(1, i)] = x1[i]
        lo[L.V(1, i)] = hi[L.V(1, i)] = v1[i]
    return lo, hi


def dual_bound(c, A_ub, b_ub, A_eq, b_eq, lo, hi, y_ub, y_eq) -> float:
    """Weak duality: for any ``y_ub <= 0`` and any ``y_eq``, every ``x`` with ``A_ub x <= b_ub``,
    ``A_eq x = b_eq``, ``lo <= x <= hi`` has ``c x >= b_ub y_ub + b_eq y_eq + sum min(r lo, r hi)``,
    ``r = c - A_ub^T y_ub - A_eq^T y_eq``."""
    y_ub = np.minimum(np.asarray(y_ub, np.float64), 0.0)
    y_eq = np.asarray(y_eq, np.float64)
    r = c - A_ub.T @ y_ub - A_eq.T @ y_eq
    return float(b_ub @ y_ub + b_eq @ y_eq + np.sum(np.minimum(r * lo, r * hi)))


def _initial_cuts(T: int, n_dir: int) -> list[tuple[int, np.ndarray]]:
    ang = 2 * np.pi * np.arange(n_dir) / n_dir
    dirs = np.stack([np.cos(ang), np.sin(ang)], -1)
    return [(t, d) for t in range(1, T + 1) for d in dirs]


def _recover(e, v, dyn: Dynamics, M) -> tuple[np.ndarray, float]:
    """Controls ``u [T, 2]`` realizing ``e_t`` for ``t = 1..T-1`` (``u_{t-1}``), and the largest violation."""
    alpha = e / dyn.a_max
    on_hi = v[1:] >= dyn.v_max * (1 - 1e-9)  # v_{t+1} at +v_max: the applied component may be larger
    on_lo = v[1:] <= -dyn.v_max * (1 - 1e-9)
    hi = np.where(on_hi, 1.0, alpha)
    lo = np.where(on_lo, -1.0, alpha)
    w, viol = accel_set.controls_for(alpha, M, lo, hi)
    u = np.zeros((e.shape[0] + 1, 2))
    u[:-1] = w * dyn.u_max
    return u, float(viol.max(initial=0.0))


def solve_episode(
    dyn: Dynamics, M, x1, v1, g, rel_tol: float = REL_TOL, n_dir: int = N_DIRECTIONS, max_rounds: int = MAX_ROUNDS
) -> LPSolution:
    """The LP for one episode. ``x1, v1 [2]``: the state at step 1; ``g [T, 2]``: targets ``g_1..g_T``."""
    g = np.asarray(g, np.float64)
    T = g.shape[0]
    if T < 2:
        raise ValueError(f"the LP needs at least 2 steps, got {T}")
    L = _Layout(T)
    sets = accel_set.accel_sets(M)
    A_eq, b_eq = _equalities(L, dyn.dt)
    (pr, pc, pv), p_rhs = _polygon_rows(L, sets.vel_H, sets.vel_h, dyn.a_max)
    lo, hi = _bounds(L, dyn, np.asarray(x1, np.float64), np.asarray(v1, np.float64), g)
    c = np.zeros(L.n)
    c[L.s :] = dyn.dt
    cuts = _initial_cuts(T, n_dir)
    for rounds in range(1, max_rounds + 1):
        (cr, cc, cv), c_rhs = _cut_rows(L, cuts, g)
        off = len(p_rhs)
        A_ub = sp.csr_matrix(
            (np.concatenate([pv, cv]), (np.concatenate([pr, np.asarray(cr, int) + off]), np.concatenate([pc, cc]))),
            shape=(off + len(c_rhs), L.n),
        )
        b_ub = np.concatenate([p_rhs, c_rhs])
        res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=np.stack([lo, hi], -1), method="highs")
        if res.status != 0:
            raise RuntimeError(f"HiGHS failed on the bound LP: {res.message}")
        z = res.x
        x = z[L.x : L.v].reshape(T, 2)
        err = x - g
        norm = np.linalg.norm(err, axis=-1)
        cost = dyn.dt * float(norm.sum())
        s = z[L.s :]
        if cost - res.fun <= rel_tol * max(res.fun, 1e-12):
            break
        new = np.flatnonzero(norm - s > 1e-12 * np.maximum(norm, 1.0))
        cuts += [(int(k) + 1, err[k] / norm[k]) for k in new if norm[k] > 0]
    bound = dual_bound(c, A_ub, b_ub, A_eq, b_eq, lo, hi, res.ineqlin.marginals, res.eqlin.marginals)
    v = z[L.v : L.e].reshape(T, 2)
    e = z[L.e : L.s].reshape(T - 1, 2)
    u, viol = _recover(e, v, dyn, sets.M)
    return LPSolution(
        bound=min(bound, float(res.fun)),
        lp_value=float(res.fun),
        cost=cost,
        x=x,
        v=v,
        e=e,
        u=u,
        violation=viol,
        rounds=rounds,
        n_cuts=len(cuts),
    )
