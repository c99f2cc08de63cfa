"""Gymnasium conventions: a recorded video plays in simulated time, the vector env
lists its render modes, native and sync vector envs give the same info keys, the time limit
follows ctrl_dt, and the documented observation size is the real one."""

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import uav_payload_env  # noqa: F401
from uav_payload_env.env import UAVPayloadEnv
from uav_payload_env.vector_env import UAVPayloadVectorEnv
from uav_payload_env.wrappers import EPISODE_METRIC_KEYS, TrackingMetrics

STILL_AIR_HOVER = {"trajectory": {"type": "hover", "duration": 2.0}, "wind": "none"}


def test_recorded_video_lasts_the_simulated_time(tmp_path):
    from gymnasium.wrappers import RecordVideo
    from moviepy import VideoFileClip

    ctrl_dt = 0.04
    env = RecordVideo(
        gym.make("UAVPayloadHover-v0", render_mode="rgb_array", ctrl_dt=ctrl_dt, **STILL_AIR_HOVER),
        str(tmp_path / "video"),
        episode_trigger=lambda e: True,
    )
    assert env.metadata["render_fps"] == pytest.approx(1 / ctrl_dt)
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, info = env.step(env.unwrapped.hover_action)
        steps += 1
        done = terminated or truncated
    env.close()
    assert truncated and steps == 50 and info["time"] == pytest.approx(2.0)
    (video,) = (tmp_path / "video").glob("*.mp4")
    with VideoFileClip(str(video)) as clip:
        # RecordVideo keeps the reset frame and one per step: (steps + 1) frames at 1 / ctrl_dt.
        assert clip.duration == pytest.approx((steps + 1) * ctrl_dt, abs=ctrl_dt)


def test_vector_env_lists_and_renders_its_modes():
    assert "rgb_array" in UAVPayloadVectorEnv.metadata["render_modes"]
    envs = gym.make_vec(
        "UAVPayload-v0", num_envs=2, vectorization_mode="vector_entry_point", render_mode="rgb_array", ctrl_dt=0.02
    )
    assert envs.metadata["render_fps"] == pytest.approx(50.0)
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and all(f.shape == (480, 640, 3) and f.dtype == np.uint8 for f in frames)
    envs.close()
    with pytest.raises(ValueError, match="render_mode"):
        UAVPayloadVectorEnv(num_envs=2, render_mode="human")


def _keys(infos):
    return set(infos)


def test_native_and_sync_vector_envs_give_the_same_info_keys():
    kwargs = dict(num_envs=2, max_episode_steps=3)
    native = gym.make_vec("UAVPayload-v0", vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec("UAVPayload-v0", vectorization_mode="sync", wrappers=[TrackingMetrics], **kwargs)
    native_infos, sync_infos = native.reset(seed=0)[1], sync.reset(seed=0)[1]
    assert _keys(native_infos) == _keys(sync_infos)
    actions = np.tile(native.unwrapped.hover_action, (2, 1))
    for step in range(3):
        native_infos = native.step(actions)[-1]
        sync_infos = sync.step(actions)[-1]
        assert _keys(native_infos) == _keys(sync_infos), step
    assert set(EPISODE_METRIC_KEYS) | {"termination_message"} <= _keys(native_infos)  # the step ending it
    assert list(native_infos["termination_code"]) == list(sync_infos["termination_code"])
    assert list(native_infos["termination_reason"]) == list(sync_infos["termination_reason"])


@pytest.mark.parametrize("ctrl_dt, steps", [(0.05, 40), (0.02, 100), (0.004, 500)])
def test_time_limit_follows_ctrl_dt(ctrl_dt, steps):
    """mission duration / ctrl_dt steps, whatever ctrl_dt is passed to gym.make or gym.make_vec."""
    env = gym.make("UAVPayloadHover-v0", ctrl_dt=ctrl_dt, **STILL_AIR_HOVER)
    env.reset(seed=0)
    taken, terminated, truncated = 0, False, False
    while not (terminated or truncated or taken > 10 * steps):
        _, _, terminated, truncated, info = env.step(env.unwrapped.hover_action)
        taken += 1
    assert truncated and not terminated and taken == steps and info["time"] == pytest.approx(2.0)
    envs = gym.make_vec("UAVPayloadHover-v0", num_envs=2, vectorization_mode="vector_entry_point", ctrl_dt=ctrl_dt)
    assert envs.unwrapped.max_episode_steps == round(10.0 / ctrl_dt)  # the registered 10 s hover


def test_registered_limits_and_explicit_overrides():
    assert (
        gym.make_vec("UAVPayload-v0", num_envs=1, vectorization_mode="vector_entry_point").unwrapped.max_episode_steps
        == 2000
    )
    env = gym.make("UAVPayload-v0", ctrl_dt=0.02, max_episode_steps=7)
    env.reset(seed=0)
    truncations = [env.step(env.unwrapped.hover_action)[3] for _ in range(7)]
    assert truncations == [False] * 6 + [True]


def test_documented_observation_size_is_the_real_one():
    env = UAVPayloadEnv()
    assert env.observation_space.shape == (36,)
    package = Path(uav_payload_env.__file__).parent
    for path in package.rglob("*.py"):
        text = path.read_text()
        assert not re.search(r"\(29,\)|\(\.\.\., 29\)|Box\(-100, 100, \(29", text), path
