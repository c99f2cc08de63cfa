"""The agent's view of the observation (`observation.agent_view`, `wrappers.AgentView`,
`agents.mixture.AgentViewVecEnv`): its entries against independent computations, and the single and
vector env giving the same views, history included, across resets."""

import gymnasium as gym
import numpy as np
import pytest

import uav_payload_env  # noqa: F401
from uav_payload_env.dynamics import rotation_matrix
from uav_payload_env.observation import OBS_SCALE, agent_view, agent_view_dim
from uav_payload_env.wrappers import AgentView


def _observation(rng):
    obs = rng.normal(0.0, 0.4, 36).astype(np.float32)
    obs[19:22] = [0.8, -0.4, -0.2]  # an absolute position the view must drop
    return obs


def test_the_view_drops_the_position_and_appends_rotation_rates_velocity_and_history():
    rng = np.random.default_rng(0)
    obs = _observation(rng)
    history = rng.uniform(-1, 1, 8).astype(np.float32)
    view = agent_view(obs, ("rotation", "body_rates", "body_velocity"), history)
    assert view.shape == (agent_view_dim(("rotation", "body_rates", "body_velocity"), 2),) == (33 + 15 + 8,)
    np.testing.assert_array_equal(view[:19], obs[:19])
    np.testing.assert_array_equal(view[19:33], obs[22:36])
    raw = obs.astype(np.float64) * OBS_SCALE
    R = rotation_matrix(*raw[6:9])
    np.testing.assert_allclose(view[33:42], R.ravel(), rtol=0, atol=1e-6)  # float32
    # Body rates from the rotation matrix alone: dR/dt = -[omega]x R (R maps inertial to body).
    eps = 1e-6
    R_dot = (rotation_matrix(*(raw[6:9] + eps * raw[9:12])) - rotation_matrix(*(raw[6:9] - eps * raw[9:12]))) / (
        2 * eps
    )
    skew = -R_dot @ R.T
    omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    np.testing.assert_allclose(view[42:45] * 5.0, omega, rtol=0, atol=1e-5)
    np.testing.assert_allclose(view[45:48] * 2.0, R @ raw[22:25], rtol=0, atol=1e-5)
    np.testing.assert_array_equal(view[48:], history)


def test_the_default_view_and_its_errors():
    obs = _observation(np.random.default_rng(1))
    assert agent_view(obs).shape == (33 + 9 + 3,) and agent_view(np.stack([obs, obs])).shape == (2, 45)
    with pytest.raises(ValueError, match="unknown agent-view extras \\['gravity'\\]"):
        agent_view(obs, ("gravity",))
    env = gym.make("UAVPayloadHover-v0")
    for bad in (-1, 33, 1.5, True):
        with pytest.raises(ValueError, match="history must be an integer"):
            AgentView(env, history=bad)


def test_single_and_vector_env_views_agree_across_resets():
    from agents.mixture import AgentViewVecEnv
    from agents.vec_env import make_sb3_vec_env

    n, history, steps = 3, 2, 140
    rng = np.random.default_rng(2)
    actions = rng.uniform(-0.3, 0.3, (steps, n, 4)).astype(np.float32)
    actions[:, :, 0] += 0.05
    kwargs = {"max_episode_steps": 60}  # episode ends inside the run: the history restarts
    venv = AgentViewVecEnv(make_sb3_vec_env("UAVPayloadHover-v0", n, seed=7, env_kwargs=kwargs), history=history)
    vector = [venv.reset()]
    terminal = {}
    for t in range(steps):
        obs, _, dones, infos = venv.step(actions[t])
        vector.append(obs)
        for i in np.flatnonzero(dones):
            terminal[(t, int(i))] = infos[i]["terminal_observation"]
    for i in range(n):
        env = AgentView(gym.make("UAVPayloadHover-v0", **kwargs), history=history)
        obs, _ = env.reset(seed=7 + i)
        np.testing.assert_array_equal(obs, vector[0][i])
        for t in range(steps):
            obs, _, terminated, truncated, _ = env.step(actions[t, i])
            if terminated or truncated:
                np.testing.assert_array_equal(obs, terminal[(t, i)])
                obs, _ = env.reset()
                # SB3's autoreset seeds nothing: the single env continues its own generator, as the vector row does
            np.testing.assert_array_equal(obs, vector[t + 1][i], err_msg=f"row {i}, step {t}")
        assert any(key[1] == i for key in terminal)
