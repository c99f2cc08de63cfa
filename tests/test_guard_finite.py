"""No NaN or inf reaches a user through any channel: observation, reward, every info
key, the episode metrics of the TrackingMetrics wrapper and of the vector env.

Inputs that no bound could keep finite are refused at construction with a ValueError naming the
argument and the bound (`uav_payload_env.bounds`); the accepted extremes (the bounds themselves, a
stiff drag, a swing at 200 rad/s next to the limit) run, and every output is checked.
"""

import enum
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import uav_payload_env  # noqa: F401
from uav_payload_env.bounds import MAX_DRAG_COEFFICIENT, MAX_ROD_LENGTH, MAX_WIND_SPEED, STATE_BOUND
from uav_payload_env.env import UAVPayloadEnv
from uav_payload_env.params import UAVParams
from uav_payload_env.trajectories import make_trajectory
from uav_payload_env.wind.models import make_wind
from uav_payload_env.wrappers import EPISODE_METRIC_KEYS, TrackingMetrics


def assert_finite(value, where="output"):
    """Every number in value (nested dicts, arrays, floats) is finite; strings and enums pass."""
    if isinstance(value, dict):
        for key, item in value.items():
            assert_finite(item, f"{where}[{key!r}]")
    elif isinstance(value, (str, enum.Enum)):
        return
    else:
        array = np.asarray(value)
        if array.dtype.kind in "fciub":
            assert np.all(np.isfinite(array)), f"{where} is not finite: {value!r}"


def run_single(env_kwargs, options=None, steps=60, action=None):
    """A TrackingMetrics-wrapped single env: every output checked; returns the last info."""
    env = TrackingMetrics(UAVPayloadEnv(**env_kwargs))
    obs, info = env.reset(seed=0, options=options)
    assert_finite(obs, "obs")
    assert_finite(info, "info")
    a = env.unwrapped.hover_action if action is None else action
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(a)
        assert_finite(obs, "obs")
        assert_finite(reward, "reward")
        assert_finite(info, "info")
        if terminated or truncated:
            assert all(key in info for key in EPISODE_METRIC_KEYS)
            break
    return info


def run_vector(env_kwargs, options=None, steps=60):
    envs = gym.make_vec(
        "UAVPayload-v0", num_envs=2, vectorization_mode="vector_entry_point", max_episode_steps=steps, **env_kwargs
    )
    obs, infos = envs.reset(seed=0, options=options)
    assert_finite(obs, "obs")
    assert_finite(infos, "infos")
    ended = False
    for _ in range(steps + 1):
        obs, rewards, terminated, truncated, infos = envs.step(np.tile(envs.unwrapped.hover_action, (2, 1)))
        assert_finite(obs, "obs")
        assert_finite(rewards, "rewards")
        assert_finite(infos, "infos")
        ended |= bool(np.any(terminated | truncated))
    assert ended  # the episode metrics were written and checked


def state_with(**entries):
    x = np.zeros(16)
    for index, value in entries.items():
        x[int(index[1:])] = value
    return x


# ---------------------------------------------------------------------------------- refused inputs
@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: UAVPayloadEnv().reset(options={"initial_state": state_with(i8=1e300)}), "initial_state.*1e\\+06"),
        (lambda: make_wind({"type": "constant", "velocity": [1e155, 0, 0]}), "velocity.*150"),
        (lambda: UAVPayloadEnv(wind={"type": "constant", "velocity": [0, 0, 1e155]}), "velocity.*150"),
        (lambda: make_wind({"type": "random_constant", "speed_range": [0, 1e3]}), "speed_range.*150"),
        (lambda: make_wind({"type": "discrete_gust", "amplitude_range": [1, 1e3]}), "amplitude_range.*150"),
        (lambda: make_wind({"type": "dryden", "sigmas": [1e3] * 3, "scale_lengths": [10] * 3}), "sigmas.*150"),
        (lambda: UAVParams(C_d_v=1e6), "C_d_v.*100"),
        (lambda: UAVPayloadEnv(params={"C_d_p": 1e6}), "C_d_p.*100"),
        (lambda: UAVParams(l=1e300), "UAVParams.l.*100"),
        (lambda: UAVParams(wind=(0.0, 1e200, 0.0)), "wind.*150"),
        (
            lambda: make_trajectory(
                {"type": "waypoints", "waypoints": [[0, 0, 0], [1.7e308, 0, 0]], "segment_times": [5]}
            ),
            "waypoints.*1e\\+06",
        ),
        (lambda: UAVPayloadEnv(trajectory={"type": "circle", "radius": 1e200}), "radius.*1e\\+06"),
        (lambda: make_trajectory({"type": "figure_eight", "amplitude": 1e200}), "amplitude.*1e\\+06"),
        (lambda: make_trajectory({"type": "circle", "radius": 6e5}), "reach.*1e\\+06"),
        (lambda: make_trajectory({"type": "hover", "position": [0, 0, -2e6]}), "position.*1e\\+06"),
    ],
)
def test_inputs_beyond_the_bounds_are_refused_by_name(make, match):
    with pytest.raises(ValueError, match=match):
        make()


class _WildTrajectory:
    """A user trajectory (not built by make_trajectory): positions scale * t, and an acceleration
    that is NaN at t = 0 and inf after it if overflow is set."""

    duration = 2.0

    def __init__(self, scale, overflow):
        self.scale, self.overflow = scale, overflow

    def evaluate(self, t):
        scalar = np.ndim(t) == 0
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.zeros((t.size, 3, 3))
        out[:, 0, 0] = self.scale * t
        if self.overflow:
            with np.errstate(invalid="ignore"):
                out[:, 2, 0] = np.inf * t
        return out[0] if scalar else out

    def to_dict(self):
        return {"type": "wild", "scale": self.scale, "overflow": self.overflow}


@pytest.mark.parametrize("scale, overflow, match", [(1.0, True, "not finite"), (1e300, False, "beyond the bound")])
def test_a_user_trajectory_that_overflows_is_refused(scale, overflow, match):
    with pytest.raises(ValueError, match=match):
        UAVPayloadEnv(trajectory=_WildTrajectory(scale, overflow))
    envs = gym.make_vec("UAVPayload-v0", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match=match):
        envs.reset(seed=0, options={"trajectory": _WildTrajectory(scale, overflow)})


# ---------------------------------------------------------------------------------- accepted extremes
EXTREMES = {
    "swing 74.99 deg at 200 rad/s": ({}, {"initial_state": state_with(i6=math.radians(74.99), i14=200.0)}),
    "velocity at the state bound": ({}, {"initial_state": state_with(i8=STATE_BOUND, i9=-STATE_BOUND)}),
    "largest drag, wind and shortest rod": (
        {
            "params": {"C_d_v": MAX_DRAG_COEFFICIENT, "C_d_p": MAX_DRAG_COEFFICIENT, "l": 0.02, "m_p": 0.01},
            "wind": {"type": "constant", "velocity": [MAX_WIND_SPEED, 0.0, 0.0]},
        },
        None,
    ),
    "longest rod in the strongest wind": (
        {"params": {"l": MAX_ROD_LENGTH}, "wind": {"type": "constant", "velocity": [0.0, 0.0, -MAX_WIND_SPEED]}},
        {"initial_state": state_with(i14=1e3, i15=-1e3)},
    ),
    "circle of the largest reach": ({"trajectory": {"type": "circle", "radius": 5e5, "period": 1.0}}, None),
}


@pytest.mark.parametrize("name", list(EXTREMES))
def test_accepted_extremes_keep_every_output_finite(name):
    env_kwargs, options = EXTREMES[name]
    info = run_single(env_kwargs, options)
    assert np.max(np.abs(info["state"])) <= STATE_BOUND
    run_vector(env_kwargs, options)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    drag=st.floats(0.0, MAX_DRAG_COEFFICIENT),
    rod=st.floats(1e-3, MAX_ROD_LENGTH),
    payload=st.floats(1e-3, 1e3),
    wind=st.floats(-0.999 * MAX_WIND_SPEED, 0.999 * MAX_WIND_SPEED),  # rounding of the direction
    velocity=st.floats(-STATE_BOUND, STATE_BOUND),
    rate=st.floats(-STATE_BOUND, STATE_BOUND),
    action=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
)
def test_extreme_accepted_inputs_keep_every_output_finite(drag, rod, payload, wind, velocity, rate, action):
    env_kwargs = {
        "params": {"C_d_v": drag, "C_d_p": drag, "l": rod, "m_p": payload},
        "wind": {"type": "constant", "velocity": [2 * wind / 3, -2 * wind / 3, wind / 3]},  # speed |wind|
    }
    options = {"initial_state": state_with(i8=velocity, i15=rate)}
    run_single(env_kwargs, options, steps=30, action=np.array(action))
