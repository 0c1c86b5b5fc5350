"""The set of accelerations one control can produce, as linear constraints (for jaxtp.baselines.lp_bound).

The environment sets ``a = clip(kappa * clip(u, ±u_max) @ M, ±a_max)`` with ``M = R(gamma)`` (a
general action map ``A`` makes it ``R(gamma) @ A``; everything here takes any invertible ``M [2, 2]``).
Since ``a_max = kappa * u_max``, in units of ``a_max`` this is ``S = c(P)``: the parallelogram
``P = [-1, 1]^2 @ M`` pushed through the componentwise clip ``c`` to ``[-1, 1]``.

Facts used (proofs in the comments of the functions):

1. ``conv(S)`` is the hull of ``c(q)`` over a finite set ``Q``: the vertices of ``P``, the points where
   ``P``'s edges cross the lines ``z_i = ±1``, and the corners of the unit box that lie in ``P``.
2. If every vertex of ``conv(S)`` lies in ``P``, then ``S = P ∩ box`` and ``S`` is convex (exact).
   This holds for every rotation: ``P`` is then a unit square turned about the origin, inside the
   disc of radius sqrt(2), so no point of ``P`` has both ``|z_1| > 1`` and ``|z_2| > 1``, and on every
   horizontal (vertical) line ``|z_2| <= 1`` the unit disc inside ``P`` reaches ``|z_1| <= 1``.
3. The velocity clip ``v' = clip(v + dt a, ±v_max)`` moves each component of the applied ``a``
   towards 0 (``v`` is inside the box, so the clip interval contains ``v``): the effective
   acceleration lies in the componentwise shrink ``S'`` of ``S``, whose hull is the hull of
   ``{(l_1 q_1, l_2 q_2): q a vertex of conv(S), l in {0, 1}^2}``. ``velocity_polygon`` is that hull.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import ConvexHull

from jaxtp.envs import plane

_SQUARE = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])  # cyclic order
TOL = 1e-9


def control_matrix(env_params: plane.EnvParams) -> np.ndarray:
    """``M [2, 2]`` of ``u' = u @ M`` exactly as the environment computes it (its float32 rotation
    matrix, cast to float64). The one place to multiply in a general action map."""
    return np.asarray(plane.rotation_matrix(float(env_params.rotation_deg)), np.float64)


def check_matrix(M) -> np.ndarray:
    M = np.asarray(M, np.float64)
    if M.shape != (2, 2) or not np.all(np.isfinite(M)):
        raise ValueError(f"control matrix must be a finite 2x2 array, got {M!r}")
    if abs(np.linalg.det(M)) < 1e-9:
        raise ValueError(f"control matrix must be invertible, got {M.tolist()} (det {np.linalg.det(M):.3g})")
    return M


def clip_candidates(M) -> np.ndarray:
    """The finite set ``Q`` of fact 1, ``[n, 2]`` (box units). ``c`` is affine on each of the 9 cells
    cut by the lines ``z_i = ±1``; ``P`` meets a cell in a polygon whose vertices are vertices of ``P``,
    crossings of ``P``'s edges with those lines, or cell corners (box corners) in ``P``. The image of
    each piece is the hull of the images of its vertices, so ``conv(c(P)) = conv(c(Q))``."""
    M = check_matrix(M)
    verts = _SQUARE @ M
    pts = [verts]
    for k in range(4):
        p, q = verts[k], verts[(k + 1) % 4]
        for i in range(2):
            for c in (-1.0, 1.0):
                if (p[i] - c) * (q[i] - c) < 0:
                    lam = (c - p[i]) / (q[i] - p[i])
                    pts.append((p + lam * (q - p))[None])
    corners = _SQUARE[np.all(np.abs(_SQUARE @ np.linalg.inv(M)) <= 1 + TOL, axis=1)]
    pts.append(corners)
    return np.concatenate(pts)


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(vertices [k, 2] counter-clockwise, H [m, 2], h [m])`` with ``H x <= h`` the hull, ``|H_j| = 1``."""
    hull = ConvexHull(points)
    H, h = hull.equations[:, :2], -hull.equations[:, 2]
    return points[hull.vertices], H, h


@dataclasses.dataclass(frozen=True)
class AccelSets:
    """Everything in units of ``a_max``. ``exact``: fact 2 holds, so ``S`` is the convex polygon
    ``hull_H a <= hull_h`` exactly; otherwise the hull is a relaxation (``S`` is not convex)."""

    M: np.ndarray  # [2, 2]
    hull_vertices: np.ndarray  # [k, 2] vertices of conv(S)
    hull_H: np.ndarray  # [m, 2]
    hull_h: np.ndarray  # [m]
    exact: bool
    vel_H: np.ndarray  # [m', 2] the hull of S' (fact 3), the LP's constraint on the effective acceleration
    vel_h: np.ndarray  # [m']
    down_closed: bool  # conv(S') == conv(S): the velocity relaxation adds no acceleration of its own


def accel_sets(M) -> AccelSets:
    M = check_matrix(M)
    verts, H, h = _hull(np.clip(clip_candidates(M), -1.0, 1.0))
    exact = bool(np.all(np.abs(verts @ np.linalg.inv(M)) <= 1 + 1e-7))
    shrunk = np.concatenate([verts, verts * [1.0, 0.0], verts * [0.0, 1.0], np.zeros((1, 2))])
    vverts, vH, vh = _hull(shrunk)
    down_closed = bool(np.all(vverts @ H.T <= h + 1e-7))
    return AccelSets(
        M=M, hull_vertices=verts, hull_H=H, hull_h=h, exact=exact, vel_H=vH, vel_h=vh, down_closed=down_closed
    )


def controls_for(alpha: np.ndarray, M, lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> tuple:
    """Controls ``w [n, 2]`` in the unit box whose clipped image realizes accelerations ``alpha [n, 2]``
    (units of ``a_max``), and the violation ``[n]`` (0 = realized exactly).

    ``lo, hi [n, 2]``: the allowed interval of each applied component (default ``alpha`` itself); the
    velocity clip widens it where the velocity ends on its wall. ``c(z_i)`` lies in ``[lo, hi]`` iff
    ``z_i`` does, with the interval opened to ``±inf`` at ``±1``. Fast path ``w = alpha M^-1``; steps
    that miss it get a 3-variable LP minimizing the largest violation."""
    from scipy.optimize import linprog

    M = check_matrix(M)
    alpha = np.asarray(alpha, np.float64)
    lo = alpha if lo is None else np.asarray(lo, np.float64)
    hi = alpha if hi is None else np.asarray(hi, np.float64)
    w = alpha @ np.linalg.inv(M)
    viol = np.maximum(np.abs(w).max(-1) - 1.0, 0.0)
    w = np.clip(w, -1.0, 1.0)
    for n in np.flatnonzero(viol > TOL):
        zlo = np.where(lo[n] <= -1 + TOL, -np.inf, lo[n])
        zhi = np.where(hi[n] >= 1 - TOL, np.inf, hi[n])
        # variables (w1, w2, e): min e  s.t.  zlo - e <= (w M)_i <= zhi + e, |w| <= 1, e >= 0
        rows, rhs = [], []
        for i in range(2):
            if np.isfinite(zhi[i]):
                rows.append([M[0, i], M[1, i], -1.0])
                rhs.append(zhi[i])
            if np.isfinite(zlo[i]):
                rows.append([-M[0, i], -M[1, i], -1.0])
                rhs.append(-zlo[i])
        res = linprog(
            [0, 0, 1],
            A_ub=np.array(rows) if rows else None,
            b_ub=np.array(rhs) if rows else None,
            bounds=[(-1, 1), (-1, 1), (0, None)],
            method="highs",
        )
        w[n], viol[n] = res.x[:2], res.x[2]
    return w, viol
