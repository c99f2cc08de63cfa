"""Thread count of the native vector env: chosen by the batch size alone, settable,
and without influence on the episodes."""

import gymnasium as gym
import numba
import numpy as np
import pytest

import uav_payload_env  # noqa: F401
from uav_payload_env.vector_env import AUTO_THREADS_MIN_ENVS, UAVPayloadVectorEnv, select_num_threads

AVAILABLE = numba.config.NUMBA_NUM_THREADS


def test_auto_selection_is_deterministic_and_one_thread_for_small_batches():
    for n in (1, 2, 4, 64, 1024, AUTO_THREADS_MIN_ENVS - 1):
        assert select_num_threads(n) == 1
        assert select_num_threads(n, "auto") == 1
    assert select_num_threads(AUTO_THREADS_MIN_ENVS) == AVAILABLE
    assert [select_num_threads(64) for _ in range(5)] == [1] * 5
    assert select_num_threads(4, AVAILABLE) == AVAILABLE
    assert UAVPayloadVectorEnv(num_envs=4).num_threads == 1


@pytest.mark.parametrize("bad", [0, -1, AVAILABLE + 1, 1.5, "all", True, None])
def test_bad_thread_counts_are_named(bad):
    with pytest.raises(ValueError, match="num_threads"):
        UAVPayloadVectorEnv(num_envs=2, num_threads=bad)


def test_num_threads_passes_through_make_vec_and_restores_the_callers_count():
    envs = gym.make_vec("UAVPayload-v0", num_envs=3, vectorization_mode="vector_entry_point", num_threads=AVAILABLE)
    assert envs.unwrapped.num_threads == AVAILABLE
    before = numba.get_num_threads()
    envs.reset(seed=0)
    envs.step(np.tile(envs.unwrapped.hover_action, (3, 1)))
    assert numba.get_num_threads() == before


def rollout(num_threads, n=40, steps=250):
    envs = UAVPayloadVectorEnv(num_envs=n, max_episode_steps=120, num_threads=num_threads, randomize=True)
    obs, _ = envs.reset(seed=3)
    rng = np.random.default_rng(0)
    record = [obs]
    for _ in range(steps):
        actions = envs.hover_action + rng.uniform(-0.4, 0.4, (n, 4))
        obs, rewards, terminated, truncated, infos = envs.step(actions)
        record += [obs, rewards, terminated, truncated, infos["state"], infos["position_error"]]
    return record


def test_episodes_are_bit_identical_whatever_the_thread_count():
    one = rollout(1)
    for threads in sorted({2, AVAILABLE} & set(range(1, AVAILABLE + 1))):
        many = rollout(threads)
        for a, b in zip(one, many, strict=True):
            np.testing.assert_array_equal(a, b)
