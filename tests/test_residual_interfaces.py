"""Residual interfaces (torque, setpoint, accel), held residuals and the current d_hat.

The references are independent loops: a plain environment with a `BaselinePolicy`, with the
residual added by hand (`combine`, or the shifted reference passed to `BaselinePolicy.act`).
"""

import gymnasium as gym
import numpy as np
import pytest

import uav_payload_env  # noqa: F401
from agents.residual import RESIDUALS, ResidualInterface, ResidualWrapper, combine
from agents.vec_env import make_sb3_vec_env
from baselines.policy import BaselinePolicy
from uav_payload_env.actuators import input_to_action

ENV_ID = "UAVPayloadTurbulence-v0"  # time-varying wind: the observer has something to track
STEPS = 120


def _single_run(env, act, steps=STEPS, seed=3):
    obs, _ = env.reset(seed=seed)
    states, rewards = [], []
    for t in range(steps):
        obs, r, term, trunc, info = env.step(act(t, obs))
        states.append(info["state"])
        rewards.append(r)
        if term or trunc:
            break
    return np.array(states), np.array(rewards)


def _baseline_run(base, steps=STEPS, seed=3):
    plain = gym.make(ENV_ID)
    policy = BaselinePolicy(base, plain)
    return _single_run(plain, lambda t, obs: policy.predict(obs, episode_start=[t == 0])[0], steps, seed)


@pytest.mark.parametrize("residual", sorted(RESIDUALS))
@pytest.mark.parametrize("base", ["dobc-tuned", "reference-tuned"])
def test_zero_residual_is_the_baseline_bit_for_bit(residual, base):
    wrapped = ResidualWrapper(gym.make(ENV_ID), base, residual=residual, include_d_hat=True,
                              include_d_hat_rate=True)  # fmt: skip
    zero = np.zeros(RESIDUALS[residual])
    s1, r1 = _single_run(wrapped, lambda t, obs: zero)
    s2, r2 = _baseline_run(base)
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_array_equal(r1, r2)


@pytest.mark.parametrize("residual", sorted(RESIDUALS))
def test_zero_residual_in_the_vector_adapter_is_the_baseline(residual):
    n = 3
    venv = make_sb3_vec_env(ENV_ID, n, base="dobc-tuned", seed=10, residual=residual, action_repeat=1)
    plain = make_sb3_vec_env(ENV_ID, n, base=None, seed=10)
    policy = BaselinePolicy("dobc-tuned", plain.venv)
    obs_r, obs_p = venv.reset(), plain.reset()
    starts = np.ones(n, dtype=bool)
    for _ in range(60):
        obs_r, rew_r, done_r, _ = venv.step(np.zeros((n, RESIDUALS[residual])))
        action = policy.predict(obs_p, episode_start=starts)[0]
        obs_p, rew_p, starts, _ = plain.step(action)
        np.testing.assert_array_equal(venv.venv.states, plain.venv.states)
        np.testing.assert_array_equal(rew_r, rew_p)
        np.testing.assert_array_equal(obs_r, obs_p)


def test_setpoint_and_accel_residuals_shift_what_the_baseline_tracks():
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=1)
    base = BaselinePolicy("dobc-tuned", env)
    for interface, a, block, shift in (
        (ResidualInterface.make("setpoint", setpoint_scale=(0.2, 0.3)), [1, -1, 0.5, 0, 1, 0], (0, 1),
         [[0.2, -0.2, 0.1], [0, 0.3, 0]]),
        (ResidualInterface.make("accel", accel_scale=2.0), [0.5, 0, -1], (2,), [[1.0, 0, -2.0]]),
    ):  # fmt: skip
        references = base.observe(obs, episode_start=[True])
        got, u = interface.command(base, np.array([a], dtype=float), base.limits)
        shifted = references.copy()
        for row, s in zip(block, shift, strict=True):
            shifted[:, row] += s
        base.observe(obs, episode_start=[True])  # the same state again: the same observer
        expected = base.act(shifted)
        np.testing.assert_array_equal(u, expected)
        np.testing.assert_array_equal(got, input_to_action(expected, base.limits).astype(np.float32))
    with pytest.raises(ValueError, match="setpoint_scale"):
        ResidualInterface.make("setpoint", setpoint_scale=-1)
    with pytest.raises(ValueError, match="unknown residual"):
        ResidualInterface.make("gains")


def test_held_residual_changes_every_k_control_steps():
    """The wrapper with action_repeat k = a hand loop where the residual changes every k steps."""
    k, steps = 4, 40
    rng = np.random.default_rng(0)
    decisions = rng.uniform(-1, 1, (steps, 4))
    held = ResidualWrapper(gym.make(ENV_ID), "dobc-tuned", residual_scale=0.3, action_repeat=k)
    obs, _ = held.reset(seed=5)
    states = []
    for j in range(steps // k):
        obs, _, term, trunc, info = held.step(decisions[j])
        states.append(info["state"])
        assert not (term or trunc)
    plain = gym.make(ENV_ID)
    policy = BaselinePolicy("dobc-tuned", plain)
    obs, _ = plain.reset(seed=5)
    expected = []
    for t in range(steps):
        u_base = policy.command(obs, episode_start=[t == 0])
        action = combine(u_base, decisions[t // k], held.step_size, policy.limits)
        obs, _, _, _, info = plain.step(action)
        if t % k == k - 1:
            expected.append(info["state"])
    np.testing.assert_array_equal(np.array(states), np.array(expected))


def test_held_residual_in_the_vector_adapter_ends_single_episodes_where_they_end():
    """Row 0 is driven into the tilt guard inside a held interval; row 1 flies on. Both equal the
    single-env wrapper with the same seed and actions; the ended row waits, unadvanced, for the
    agent's first decision of its new episode."""
    k, n = 7, 2  # row 0 ends at control step 120 = 17 k + 1
    venv = make_sb3_vec_env(ENV_ID, n, base="dobc-tuned", seed=20, residual_scale=1.0, action_repeat=k)
    push = np.array([[0.0, 1.0, 0.0, 0.0], [0.1, 0.0, 0.0, 0.0]])
    singles = []
    for i in range(n):
        env = ResidualWrapper(gym.make(ENV_ID), "dobc-tuned", residual_scale=1.0, action_repeat=k)
        env.reset(seed=20 + i)
        singles.append(env)
    venv.reset()
    ended_at = None
    for step in range(200):
        obs, rewards, dones, infos = venv.step(push)
        for i, env in enumerate(singles):
            if i == 0 and ended_at is not None:
                continue
            s_obs, s_rew, s_term, s_trunc, s_info = env.step(push[i])
            assert rewards[i] == pytest.approx(s_rew, rel=1e-6, abs=1e-6)
            assert bool(dones[i]) == (s_term or s_trunc)
            if not dones[i]:
                np.testing.assert_array_equal(venv.venv.states[i], s_info["state"])
                np.testing.assert_array_equal(obs[i], s_obs)
        if dones[0]:
            ended_at = step
            info = infos[0]
            length = info["episode"]["l"]
            assert length % k != 0, "the push must end the episode inside a held interval for this test"
            assert info["termination_code"] != 0 and not info["TimeLimit.truncated"]
            assert venv.venv._ctrl_step[0] == 0  # the new episode was not advanced in the held steps
            assert not dones[1]
            break
    assert ended_at is not None
    # The new episode's first decision: its first control step comes next.
    venv.step(np.zeros((n, 4)))
    assert venv.venv._ctrl_step[0] == k


@pytest.mark.parametrize("vector", [False, True])
def test_d_hat_in_the_observation_is_the_current_estimate(vector):
    """The d_hat appended to observation t is what the baseline uses for its command at t."""
    plain = gym.make(ENV_ID)
    policy = BaselinePolicy("dobc-tuned", plain)
    obs, _ = plain.reset(seed=8)
    expected = []
    for t in range(50):
        u = policy.command(obs, episode_start=[t == 0])
        expected.append(policy.d_hat[0].astype(np.float32))
        obs, *_ = plain.step(input_to_action(u, policy.limits).astype(np.float32))
    got = []
    if vector:
        venv = make_sb3_vec_env(ENV_ID, 1, base="dobc-tuned", seed=8, include_d_hat=True, residual="setpoint")
        o = venv.reset()
        for _ in range(50):
            got.append(o[0, 36:42])
            o, *_ = venv.step(np.zeros((1, 6)))
    else:
        env = ResidualWrapper(gym.make(ENV_ID), "dobc-tuned", include_d_hat=True, residual="setpoint")
        o, _ = env.reset(seed=8)
        for _ in range(50):
            got.append(o[36:42])
            o, *_ = env.step(np.zeros(6))
    np.testing.assert_array_equal(np.array(got), np.array(expected))
    assert np.abs(np.array(expected)[-1]).max() > 0.05  # the turbulence's drag is being estimated


def test_d_hat_rate_extra_is_the_change_per_second():
    env = ResidualWrapper(gym.make(ENV_ID), "dobc-tuned", include_d_hat=True, include_d_hat_rate=True)
    obs, _ = env.reset(seed=2)
    assert obs.shape == (48,) and np.all(obs[42:48] == 0)
    previous = obs[36:42].astype(np.float64)
    for _ in range(30):
        obs, *_ = env.step(np.zeros(4))
    for _ in range(3):
        previous = obs[36:42].astype(np.float64)
        obs, *_ = env.step(np.zeros(4))
        rate = (obs[36:42].astype(np.float64) - previous) / 0.01 / 10.0
        np.testing.assert_allclose(obs[42:48], rate, atol=1e-3)


def test_residual_penalty_is_in_the_agents_reward_only():
    k, c = 3, 0.05
    plain = make_sb3_vec_env(ENV_ID, 2, base="dobc-tuned", seed=4, residual="setpoint", action_repeat=k)
    taxed = make_sb3_vec_env(ENV_ID, 2, base="dobc-tuned", seed=4, residual="setpoint", action_repeat=k,
                             residual_penalty=c)  # fmt: skip
    plain.reset(), taxed.reset()
    action = np.array([[0.5, -0.2, 0.0, 0.1, 0.0, 2.0], [0.0] * 6])  # 2.0 is clipped to 1 for the penalty too
    for _ in range(5):
        _, r_plain, _, _ = plain.step(action)
        _, r_taxed, _, _ = taxed.step(action)
        expected = r_plain.astype(np.float64) - c * k * np.array([0.25 + 0.04 + 0.01 + 1.0, 0.0])
        np.testing.assert_allclose(r_taxed, expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(plain.venv.states, taxed.venv.states)
    np.testing.assert_array_equal(plain._returns, taxed._returns)  # episode returns are the env's
    with pytest.raises(ValueError, match="residual_penalty"):
        make_sb3_vec_env(ENV_ID, 1, base="dobc-tuned", residual_penalty=-1.0)


def test_residual_rate_penalty_charges_the_jumps_of_the_held_residual():
    c = 0.5
    plain = make_sb3_vec_env(ENV_ID, 1, base="dobc-tuned", seed=6, residual="accel", action_repeat=2)
    taxed = make_sb3_vec_env(ENV_ID, 1, base="dobc-tuned", seed=6, residual="accel", action_repeat=2,
                             residual_rate_penalty=c)  # fmt: skip
    plain.reset(), taxed.reset()
    actions = [[0.2, 0.0, 0.0], [0.2, 0.0, 0.0], [-0.3, 0.1, 0.0]]
    expected_penalty = [0.0, 0.0, c * (0.25 + 0.01)]  # the first action of an episode is free
    for a, p in zip(actions, expected_penalty, strict=True):
        _, r_plain, _, _ = plain.step(np.array([a]))
        _, r_taxed, _, _ = taxed.step(np.array([a]))
        assert r_taxed[0] == pytest.approx(r_plain[0] - p, abs=1e-5)
