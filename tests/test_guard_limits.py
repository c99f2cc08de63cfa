"""Usage errors of the vector env and the size limits of an episode: each refused
with a named error (the parameter, the value and the limit) instead of a silent run, a warning,
a MemoryError or a minute-long reset."""

import time

import gymnasium as gym
import numpy as np
import pytest

import uav_payload_env  # noqa: F401
from uav_payload_env.bounds import MAX_GUSTS, MAX_MISSION_DURATION, MAX_MISSION_STEPS, MAX_SUBSTEPS
from uav_payload_env.env import UAVPayloadEnv
from uav_payload_env.trajectories import make_trajectory
from uav_payload_env.wind.models import make_wind


def make_vec(n=2, **kwargs):
    return gym.make_vec("UAVPayload-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def test_vector_step_before_reset_raises_like_the_single_env():
    single = gym.make("UAVPayload-v0")
    with pytest.raises(Exception, match="reset"):
        single.step(single.action_space.sample())
    envs = make_vec()
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        envs.step(np.zeros((2, 4)))
    envs.reset(seed=0, options={"reset_mask": np.array([True, False])})
    with pytest.raises(RuntimeError, match=r"\[1\] were never reset"):
        envs.step(np.zeros((2, 4)))
    envs.reset(seed=0)
    envs.step(np.zeros((2, 4)))


def test_complex_actions_are_refused_not_truncated():
    env = UAVPayloadEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be real"):
        env.step(np.array([0.1 + 1e-3j, 0, 0, 0]))
    with pytest.raises(ValueError, match="action must be real"):
        env.step([0.0, 1j, 0.0, 0.0])
    envs = make_vec()
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="actions must be real"):
        envs.step(np.zeros((2, 4), dtype=np.complex128))


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: make_trajectory({"type": "hover", "duration": 1e9}), "duration must be <= 86400 s.*1000000000"),
        (lambda: UAVPayloadEnv(trajectory={"type": "circle", "duration": 1e9}), "duration must be <= 86400"),
        (
            lambda: make_trajectory(
                {"type": "waypoints", "waypoints": [[0, 0, 0], [1, 0, 0]], "segment_times": [5], "hold_time": 1e9}
            ),
            "mission duration.*86400",
        ),
        (
            lambda: UAVPayloadEnv(
                trajectory={"type": "hover", "duration": MAX_MISSION_DURATION}, ctrl_dt=0.002, sim_dt=0.002
            ),
            r"mission duration / ctrl_dt = 86400 s / 0.002 s = 4.32e\+07 control steps, beyond the limit of 1,000,000",
        ),
        (lambda: UAVPayloadEnv(ctrl_dt=30.0, sim_dt=0.002), "15000 substeps, beyond the limit of 10,000"),
        (lambda: make_wind({"type": "discrete_gust", "n_gusts": 10_000_000}), "n_gusts must be <= 1000.*10000000"),
    ],
)
def test_size_limits_are_named(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_a_user_trajectory_longer_than_the_step_limit_is_refused_before_allocating():
    class Endless:
        duration = 1e9

        def evaluate(self, t):
            raise AssertionError("the grid must not be evaluated")

        def to_dict(self):
            return {"type": "endless"}

    with pytest.raises(ValueError, match="1e\\+11 control steps"):
        UAVPayloadEnv(trajectory=Endless())


def test_the_limits_themselves_are_accepted_and_cheap():
    """At the bounds: a mission of MAX_MISSION_STEPS control steps, MAX_SUBSTEPS substeps and
    MAX_GUSTS gusts construct and reset in well under the 62 s of n_gusts = 1e7."""
    start = time.perf_counter()
    duration = MAX_MISSION_STEPS * 0.02 - 2.0  # the preview horizon adds a few steps to the grid
    env = UAVPayloadEnv(
        trajectory={"type": "hover", "duration": duration},
        wind={"type": "discrete_gust", "n_gusts": MAX_GUSTS},
        ctrl_dt=0.02,
        sim_dt=0.02 / MAX_SUBSTEPS,
    )
    env.reset(seed=0)
    env.step(env.hover_action)
    assert time.perf_counter() - start < 20.0  # about 1 s here; generous for a loaded CI machine
