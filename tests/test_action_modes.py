"""The environment's action modes and rewards: the paper's inputs and collective thrust with body
rates through the rate loop (`actuators.RateLoop`), the tracking and the bounded reward, and the
success flag of an episode's final info.

Tolerances: the rate loop's step response is compared with the first-order lag exp(-k_p t) it is
designed to be; the loop runs at the 2 ms RK5 step (not continuously) and the body rates couple
through Euler's equations and the payload, so the comparison allows 10% of the step.
"""

import math

import gymnasium as gym
import numpy as np
import pytest

import uav_payload_env  # noqa: F401
from uav_payload_env.actuators import ActuatorLimits, RateLoop, rate_loop_input
from uav_payload_env.kernels.rate_loop import rate_loop_input_into
from uav_payload_env.metrics import SUCCESS_MEAN_ERROR
from uav_payload_env.params import UAVParams

HOVER = {"trajectory": {"type": "hover", "duration": 2.0}, "wind": "none"}


@pytest.mark.parametrize("mode", ["inputs", "rates", "attitude"])
def test_the_hover_action_holds_hover_in_every_mode(mode):
    env = gym.make("UAVPayloadHover-v0", action_mode=mode, wind="none")
    obs, _ = env.reset(seed=0)
    hover = env.unwrapped.hover_action
    if mode != "inputs":
        np.testing.assert_array_equal(hover, np.zeros(4))
    for _ in range(300):
        obs, _, terminated, truncated, info = env.step(hover)
        assert not terminated
    # Still air, nominal vehicle: the hover action holds the start to round-off of the thrust map.
    assert np.max(np.abs(info["state"])) < 1e-3
    assert info["input"][0] == pytest.approx(UAVParams().hover_thrust, abs=1e-9 if mode != "inputs" else 1e-3)


@pytest.mark.parametrize("attitude", [False, True])
def test_the_compiled_loop_equals_the_readable_one(attitude):
    rng = np.random.default_rng(0)
    params, limits, loop = UAVParams(), ActuatorLimits(), RateLoop(gain=(20.0, 30.0, 10.0), attitude_gain=7.0)
    p, lim = params.as_array(), limits.as_array()
    packed = loop.as_array(-params.hover_thrust, attitude=attitude)
    inertia = (params.I_xx, params.I_yy, params.I_zz)
    for _ in range(200):
        x = rng.normal(0, 0.5, 16)
        a = rng.uniform(-1.3, 1.3, 4)
        u = np.empty(4)
        rate_loop_input_into(x, np.clip(a, -1, 1), packed, p, lim, u)
        expected = rate_loop_input(x, a, loop, -params.hover_thrust, inertia, limits, attitude=attitude)
        np.testing.assert_allclose(u, expected, atol=1e-12)


def test_the_attitude_mode_reaches_the_commanded_tilt_and_stays_within_its_limit():
    env = gym.make("UAVPayload-v0", action_mode="attitude", **HOVER)
    env.reset(seed=0)
    loop = env.unwrapped.rate_loop
    command = 0.4  # 20 deg of roll
    rolls = []
    for _ in range(150):  # 1.5 s: the outer loop's time constant is 1 / k_a = 0.2 s
        _, _, terminated, _, info = env.step(np.array([0.0, command, 0.0, 0.0]))
        assert not terminated
        rolls.append(info["state"][3])
    assert rolls[-1] == pytest.approx(command * loop.tilt_limit, rel=0.05)  # the payload's swing pulls a little
    env.reset(seed=0)
    tilts = []
    for _ in range(200):  # the largest command: the tilt stays at the limit, short of the 60 deg termination
        _, _, terminated, _, info = env.step(np.array([0.3, 1.0, -1.0, 1.0]))
        tilts.append(max(abs(info["state"][3]), abs(info["state"][4])))
        if terminated:
            break
    assert max(tilts) < loop.tilt_limit * 1.05 < env.unwrapped.max_tilt


def test_the_rate_loop_tracks_a_step_in_body_rate_as_a_first_order_lag():
    env = gym.make("UAVPayload-v0", action_mode="rates", **HOVER)
    env.reset(seed=0)
    k_p, command = env.unwrapped.rate_loop.gain[0], 0.25  # 1 rad/s of roll rate (a = 0.25 of 4 rad/s)
    times, rates = [], []
    for step in range(1, 16):  # 150 ms: three time constants, the roll stays below 9 deg
        _, _, terminated, _, info = env.step(np.array([0.0, command, 0.0, 0.0]))
        assert not terminated
        state = info["state"]
        phi, theta = state[3], state[4]
        omega_x = state[11] - math.sin(theta) * state[13]
        times.append(step * env.unwrapped.ctrl_dt)
        rates.append(omega_x)
    expected = 4.0 * command * (1.0 - np.exp(-k_p * np.array(times)))
    np.testing.assert_allclose(rates, expected, atol=0.1 * 4.0 * command)
    assert rates[-1] == pytest.approx(1.0, abs=0.06)  # settled at the command
    assert abs(phi) < math.radians(9.0)


def test_single_and_vector_env_agree_in_the_rates_mode():
    n, steps = 3, 60
    kwargs = {"action_mode": "rates", "reward": "bounded"}
    rng = np.random.default_rng(1)
    actions = rng.uniform(-0.4, 0.4, (steps, n, 4)).astype(np.float32)
    venv = gym.make_vec("UAVPayloadRandomized-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    vector = [venv.reset(seed=5)[0]]
    rewards = []
    for t in range(steps):
        obs, r, *_ = venv.step(actions[t])
        vector.append(obs)
        rewards.append(r)
    for i in range(n):
        env = gym.make("UAVPayloadRandomized-v0", **kwargs)
        obs, _ = env.reset(seed=5 + i)
        np.testing.assert_array_equal(obs, vector[0][i])
        for t in range(steps):
            obs, r, terminated, _, _ = env.step(actions[t, i])
            assert not terminated
            np.testing.assert_array_equal(obs, vector[t + 1][i])
            assert r == rewards[t][i]


def test_the_general_path_equals_the_compiled_step_in_the_rates_mode():
    n = 4
    kwargs = {"action_mode": "rates", "max_episode_steps": 200}
    rng = np.random.default_rng(2)
    a, b = (
        gym.make_vec("UAVPayloadHover-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs).unwrapped
        for _ in range(2)
    )
    a.reset(seed=3)
    b.reset(seed=3)
    everyone = np.ones(n, dtype=bool)
    for _ in range(50):
        action = rng.uniform(-0.3, 0.3, (n, 4))
        out_a = a.step(action)  # the common case: one compiled call
        out_b = b.step(action, active=everyone)  # an explicit mask: the general path
        np.testing.assert_array_equal(out_a[0], out_b[0])
        np.testing.assert_array_equal(out_a[1], out_b[1])
        np.testing.assert_array_equal(out_a[4]["input"], out_b[4]["input"])


def test_the_bounded_reward_is_positive_at_zero_error_and_has_no_termination_penalty():
    env = gym.make("UAVPayload-v0", reward="bounded", **HOVER)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.unwrapped.hover_action)
    assert info["reward_terms"]["tracking"] == pytest.approx(1.0 - math.tanh(info["position_error"] / 0.5))
    assert info["reward_terms"]["termination"] == 0.0 and 0.99 < reward <= 1.0
    env.reset(seed=0)
    for _ in range(400):  # full thrust up: the error bound ends the episode
        _, reward, terminated, _, info = env.step(np.array([1.0, 0.0, 0.0, 0.0]))
        if terminated:
            break
    assert terminated and info["reward_terms"]["termination"] == 0.0 and -0.75 <= reward <= 1.0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"action_mode": "velocity"}, "action_mode must be one of"),
        ({"reward": "sparse"}, "reward must be one of"),
        ({"action_mode": {"gain": 0.0}}, "RateLoop.gain must lie in"),
        ({"action_mode": {"rate_limits": [4.0, 4.0, 50.0]}}, "RateLoop.rate_limits must lie in"),
        ({"action_mode": {"bandwidth": 3.0}}, "action_mode must be one of"),
    ],
)
def test_bad_modes_and_loops_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("UAVPayload-v0", **kwargs)


def test_a_controller_refuses_the_rates_mode():
    from agents.vec_env import make_sb3_vec_env
    from baselines.policy import BaselinePolicy

    with pytest.raises(ValueError, match="action_mode is 'rates'"):
        BaselinePolicy("dobc", gym.make("UAVPayload-v0", action_mode="rates"))
    with pytest.raises(ValueError, match="action_mode is 'rates'"):
        make_sb3_vec_env("UAVPayload-v0", 2, base="dobc", env_kwargs={"action_mode": "rates"})


def test_success_is_a_flown_mission_within_the_mean_error():
    from uav_payload_env.wrappers import TrackingMetrics

    env = TrackingMetrics(gym.make("UAVPayload-v0", **HOVER))
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(env.unwrapped.hover_action)
        done = terminated or truncated
    assert info["is_success"] == 1.0 and info["iae_mission"] / 2.0 < SUCCESS_MEAN_ERROR
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0, 0.0, 0.0]))
        done = terminated or truncated
    assert terminated and info["is_success"] == 0.0


def test_episode_reward_terms_reach_the_sb3_infos():
    from agents.vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env("UAVPayload-v0", 2, seed=0, env_kwargs={**HOVER, "reward": "bounded"})
    venv.reset()
    total = np.zeros(2)
    for _ in range(250):
        _, rewards, dones, infos = venv.step(np.zeros((2, 4), dtype=np.float32))
        total += rewards
        if dones.all():
            break
    terms = infos[0]["episode_reward_terms"]
    assert set(terms) == {"tracking", "swing", "effort", "termination"}
    assert sum(terms.values()) == pytest.approx(infos[0]["episode"]["r"], rel=1e-9)
