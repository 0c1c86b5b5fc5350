"""The Gymnasium environment: registration, check_env, numpy in/out, rgb frames, and the same
dynamics and reward as the plane task."""

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from jaxtp.envs import gym_env, plane  # noqa: E402


@pytest.mark.parametrize("env_id", ["jaxtp/Plane-v0", "jaxtp/PlaneMoving-v0"])
def test_check_env_passes_and_the_spec_is_registered(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    assert env.spec.max_episode_steps == plane.EnvParams().episode_steps
    check_env(env.unwrapped, skip_render_check=False)
    assert env.unwrapped.params.moving_fraction == (1.0 if "Moving" in env_id else 0.0)
    env.close()


def test_make_by_module_path_imports_the_module():
    env = gym.make("jaxtp.envs.gym_env:jaxtp/Plane-v0")
    obs, info = env.reset(seed=0)
    assert isinstance(obs, np.ndarray) and obs.dtype == np.float32 and obs.shape == (8,)


def test_episode_is_numpy_truncated_at_T_and_its_return_is_minus_J():
    env = gym_env.PlaneEnv(render_mode="rgb_array")
    obs, _ = env.reset(seed=4)
    dt, T = float(env.params.dt), env.params.episode_steps
    rewards, dists, pos = [], [], []
    rng = np.random.default_rng(0)
    for t in range(T):
        obs, r, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        assert isinstance(obs, np.ndarray) and obs.shape == (8,) and isinstance(r, float)
        assert not terminated and truncated == (t == T - 1)
        target = np.asarray(plane.target_vector(env.state, env.params))
        np.testing.assert_allclose(obs[4:], target, atol=1e-6)
        pos.append(np.asarray(env.state.pos))
        rewards.append(r)
        dists.append(np.linalg.norm(pos[-1] - target[:2]))
    # the reward is -dt * |pos - target| of the step just taken, so the return is -J
    np.testing.assert_allclose(rewards, -dt * np.asarray(dists), rtol=1e-4, atol=1e-7)
    frame = env.render()
    assert frame is not None and frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # arena, trail, target, agent drawn


def test_reset_with_a_seed_replays_the_episode():
    a, b = gym_env.PlaneEnv(), gym_env.PlaneEnv()
    oa, _ = a.reset(seed=123)
    ob, _ = b.reset(seed=123)
    np.testing.assert_array_equal(oa, ob)
    u = np.array([0.5, -0.5], np.float32)
    np.testing.assert_array_equal(a.step(u)[0], b.step(u)[0])
    oc, _ = b.reset(seed=124)
    assert not np.array_equal(oa, oc)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="render_mode"):
        gym_env.PlaneEnv(render_mode="human")
    env = gym_env.PlaneEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, np.float32))
