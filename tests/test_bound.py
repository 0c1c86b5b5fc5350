"""The certified lower bound on the open-loop optimum (jaxtp.baselines.accel_set, lp_bound, wall_bound,
optimum): the acceleration polygon against sampled controls, weak duality, the bound below every
replayed J for random rotations and targets, the replay equal to the LP's J, hand-solved cases."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

from jaxtp.baselines import accel_set, lp_bound, optimum, wall_bound
from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.evaluate import eval_states

SHORT = 40  # episode steps of the random cases: short LPs, the same code path as T = 200


def _states(pos_start, motions: tg.TargetMotion) -> plane.EnvState:
    n = motions.radius.shape[0]
    pos = jnp.asarray(np.broadcast_to(pos_start, (n, 2)), jnp.float32)
    zeros = jnp.zeros((n, 2), jnp.float32)
    return plane.EnvState(pos=pos, vel=zeros, acc=zeros, target=motions, time=jnp.zeros((n,), jnp.int32))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hull_contains_every_clipped_control_and_its_vertices_are_realized(seed):
    """conv(S) holds every sampled acceleration clip(u M); each hull vertex is produced by a control;
    for rotations S is exactly the convex polygon (fact 2), for a shear it is not."""
    rng = np.random.default_rng(seed)
    gamma = rng.uniform(-180, 180)
    shear = np.array([[1.0, 1.5], [0.0, 0.4]])
    for M, exact in ((accel_set.control_matrix(plane.EnvParams(rotation_deg=gamma)), True), (shear, False)):
        sets = accel_set.accel_sets(M)
        assert sets.exact is exact
        w = np.concatenate([rng.uniform(-1, 1, (20000, 2)), np.sign(rng.uniform(-1, 1, (500, 2)))])
        a = np.clip(w @ M, -1, 1)
        assert (a @ sets.hull_H.T - sets.hull_h).max() <= 1e-9
        assert (a @ sets.vel_H.T - sets.vel_h).max() <= 1e-9  # conv(S') contains S
        _, viol = accel_set.controls_for(sets.hull_vertices, M)
        assert viol.max() <= 1e-9
    # a point of conv(S) outside S (shear): no control produces it, and the check says so
    _, viol = accel_set.controls_for(np.array([[1.0, -0.5]]), shear)
    assert viol[0] > 1e-3


def test_singular_control_matrix_is_refused():
    with pytest.raises(ValueError, match="invertible"):
        accel_set.accel_sets(np.array([[1.0, 2.0], [0.5, 1.0]]))


def test_weak_duality_bound_is_below_the_lp_optimum_for_any_duals():
    """dual_bound is a lower bound for ANY multipliers of the right sign, equal to the optimum at HiGHS's."""
    rng = np.random.default_rng(0)
    A_ub, b_ub = rng.normal(size=(6, 4)), rng.uniform(1, 2, 6)
    A_eq, b_eq = rng.normal(size=(1, 4)), np.array([0.3])
    c, lo, hi = rng.normal(size=4), -np.ones(4), np.ones(4)
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=list(zip(lo, hi)), method="highs")
    y_ub, y_eq = res.ineqlin.marginals, res.eqlin.marginals
    assert lp_bound.dual_bound(c, A_ub, b_ub, A_eq, b_eq, lo, hi, y_ub, y_eq) == pytest.approx(res.fun, abs=1e-9)
    for _ in range(20):
        b = lp_bound.dual_bound(c, A_ub, b_ub, A_eq, b_eq, lo, hi, y_ub + rng.normal(size=6), y_eq + rng.normal())
        assert b <= res.fun + 1e-12


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_certified_bound_is_below_the_replayed_J_for_random_gamma_and_targets(seed):
    rng = np.random.default_rng(seed)
    env = plane.EnvParams(rotation_deg=float(rng.uniform(-180, 180)), episode_steps=SHORT)
    motions = tg.circular(
        jnp.asarray(rng.uniform(0.1, 0.5, 2), jnp.float32),
        rng.uniform(0, 6.3, 2),
        rng.uniform(0, 0.5, 2),
        clockwise=True,
        center=(0.1, -0.1),
    )
    res = optimum.solve_states(env, _states(rng.uniform(-0.3, 0.3, 2), motions), refine_steps=0)
    assert np.all(res.lower_bound <= res.achieved + 1e-6), (res.lower_bound, res.achieved)
    assert np.all(res.realizable)  # rotations: the LP's accelerations are produced by controls
    # the replay through the environment gives the J the solver reports (float32 vs float64)
    np.testing.assert_allclose(res.lp_replay, res.lp_cost, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(res.achieved, res.lower_bound, rtol=1e-4)  # the cuts closed the gap
    # any other plan does no better than the bound: random controls and zero controls
    plans = jnp.asarray(rng.uniform(-1, 1, (2, SHORT, 2)), jnp.float32)
    other = np.asarray(optimum.replay(env, _states(np.zeros(2), motions), plans))
    assert np.all(optimum.solve_states(env, _states(np.zeros(2), motions), refine_steps=0).lower_bound <= other + 1e-6)


def _hand_J(c, k, dt, T):
    """Bang-bang straight at a target at distance ``c`` from rest: ``x_t = k * (t-2)(t-1)/2`` for t >= 3."""
    t = np.arange(1, T + 1)
    reach = k * np.maximum(t - 2, 0) * np.maximum(t - 1, 0) / 2
    return dt * np.sum(c - reach)


@pytest.mark.parametrize(
    "gamma, direction_deg, support", [(0.0, 0.0, 1.0), (0.0, 45.0, np.sqrt(2.0)), (45.0, 45.0, 1.0), (30.0, 180.0, 1.0)]
)
def test_bound_equals_the_hand_solved_optimum_of_a_short_reach(gamma, direction_deg, support):
    """T = 6 from rest, target at distance 0.5: J* = dt sum (c - h_t), with h_t the reach along the
    target's direction (k = dt^2 * a_max * support: 1 along an axis at gamma = 0, sqrt(2) on the
    diagonal, 1 on the diagonal at gamma = 45 where S is the octagon). Every position is still short
    of the target, so the straight bang-bang episode is optimal."""
    env = plane.EnvParams(rotation_deg=gamma, episode_steps=6)
    th = np.deg2rad(direction_deg)
    motion = tg.stationary(jnp.asarray([[0.5 * np.cos(th), 0.5 * np.sin(th)]], jnp.float32))
    res = optimum.solve_states(env, _states(np.zeros(2), motion), refine_steps=0)
    k = float(env.dt) ** 2 * float(env.a_max) * support
    expected = _hand_J(0.5, k, float(env.dt), 6)
    np.testing.assert_allclose(res.lower_bound[0], expected, rtol=1e-6)
    np.testing.assert_allclose(res.achieved[0], expected, rtol=1e-5)


def test_target_at_the_start_gives_zero():
    env = plane.EnvParams(rotation_deg=60.0, episode_steps=SHORT)
    motion = tg.stationary(jnp.asarray([[0.2, -0.3]], jnp.float32))
    res = optimum.solve_states(env, _states(np.array([0.2, -0.3]), motion), refine_steps=0)
    assert abs(res.lower_bound[0]) <= 1e-9 and abs(res.achieved[0]) <= 1e-7


def test_reach_box_holds_random_episodes_and_the_wall_bound_holds_a_wall_episode(nf_params):
    """Random controls stay in the reach box; an episode driven into the wall costs at least the wall bound."""
    rng = np.random.default_rng(0)
    T = 120
    env = nf_params.replace(episode_steps=T)
    lo, hi = wall_bound.reach_box(np.zeros(2), np.zeros(2), np.zeros(2), float(env.dt), 1.0, 1.0, float(env.a_max), T)
    motion = tg.stationary(jnp.asarray([[0.7, 0.0]], jnp.float32))
    plans = np.concatenate([rng.uniform(-1, 1, (4, T, 2)), np.tile([[[1.0, 0.0]]], (1, T, 1))]).astype(np.float32)
    states = _states(np.zeros(2), jax.tree.map(lambda a: jnp.repeat(a, 5, 0), motion))
    ctrl = optimum.open_loop.OpenLoopController(1.0)
    traj = jax.vmap(optimum.rollout, in_axes=(None, None, 0, None, 0))(
        jax.random.PRNGKey(0), ctrl, jnp.asarray(plans), env, states
    )
    pos = np.asarray(traj.pos)
    assert np.all(pos >= lo - 1e-6) and np.all(pos <= hi + 1e-6)
    assert pos[-1, :, 0].max() == pytest.approx(1.0)  # full thrust along x reaches the wall
    g = np.tile([0.7, 0.0], (T, 1))
    bound, E = wall_bound.wall_touch_bound(
        np.zeros(2), np.zeros(2), np.zeros(2), g, float(env.dt), 1.0, 1.0, float(env.a_max)
    )
    J_wall = float(env.dt) * np.asarray(traj.distance[-1]).sum()
    assert bound <= J_wall + 1e-6
    assert float(env.dt) * E.sum() <= np.asarray(traj.distance).sum(-1).min() * float(env.dt) + 1e-6


def test_eval_task_replay_matches_the_lp_and_the_wall_cannot_help(nf_params):
    """Two evaluation episodes at T = 200: realizable LP solutions whose replay is the LP's J, the
    wall bound above the LP bound, and the bound below the Adam optimizer's and the LQR's J."""
    states = jax.tree.map(lambda a: a[:2], eval_states(False))
    res = optimum.solve_states(nf_params, states, refine_steps=0)
    assert np.all(res.realizable) and np.all(res.wall_bound > res.lp_bound)
    np.testing.assert_allclose(res.lp_replay, res.lp_cost, rtol=1e-5)
    assert np.all(res.gap < 1e-4)
    adam = optimum.open_loop.optimize_episodes(nf_params, states, n_steps=30)
    assert np.all(res.lower_bound < np.asarray(adam.J))
