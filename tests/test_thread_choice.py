"""`thread_choice.ThreadChooser` (the vector env's num_threads="adaptive") on synthetic timings.

The chooser only decides which count runs; that the episodes do not depend on it is
tests/test_guard_threads.py's. Here the seconds per call are given, so every decision is exact.
"""

import numpy as np
import pytest

from uav_payload_env.thread_choice import FixedThreads, ThreadChooser
from uav_payload_env.vector_env import UAVPayloadVectorEnv


def drive(chooser, seconds_of, calls):
    """Run `calls` calls whose duration is seconds_of(threads, call index); returns the counts used."""
    used = []
    for k in range(calls):
        threads = chooser.next()
        used.append(threads)
        chooser.record(threads, seconds_of(threads, k))
    return np.array(used)


def test_switches_to_the_faster_count_and_stays():
    chooser = ThreadChooser(threads=2)
    used = drive(chooser, lambda t, k: 1.0 if t == 1 else 0.55, 2000)
    assert chooser.current == 2 and chooser.switches == 1
    assert used[:32].tolist() == [1] * 32  # one thread until the first probe
    assert np.mean(used[100:] == 2) > 0.98  # later: the probes of one thread are the rest (5 calls each)


def test_a_small_gain_is_not_worth_a_switch():
    chooser = ThreadChooser(threads=2, margin=0.1)
    drive(chooser, lambda t, k: 1.0 if t == 1 else 0.95, 3000)
    assert chooser.current == 1 and chooser.switches == 0


def test_hopeless_probes_cost_one_call_each_and_back_off():
    """On a busy host two threads can be 100x slower: each probe is given up after its first call,
    and the probes thin out, so the slow calls stay a small share of the time."""
    chooser = ThreadChooser(threads=2, first_interval=32, max_interval=4096)
    calls = 20_000
    used = drive(chooser, lambda t, k: 1.0 if t == 1 else 100.0, calls)
    slow = int(np.sum(used == 2))
    assert chooser.current == 1
    assert slow == chooser.probes  # one call per probe
    assert slow <= 12  # 32, 64, ..., 4096, then every 4096 calls
    assert 100.0 * slow / (calls - slow + 100.0 * slow) < 0.06  # under 6 % of the time


def test_follows_a_change_of_load():
    """Two threads faster, then (another job starts) four times slower: the chooser comes back to one."""
    chooser = ThreadChooser(threads=2)
    drive(chooser, lambda t, k: 1.0 if t == 1 else 0.5, 500)
    assert chooser.current == 2
    drive(chooser, lambda t, k: 1.0 if t == 1 else 4.0, 500)
    assert chooser.current == 1


def test_one_thread_available_means_no_choice():
    chooser = ThreadChooser(threads=1)
    assert set(drive(chooser, lambda t, k: 1.0, 200)) == {1}
    assert chooser.probes == 0


@pytest.mark.parametrize("bad", [dict(threads=0), dict(probe_calls=1)])
def test_bad_settings_are_named(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        ThreadChooser(**bad)


def test_vector_env_modes():
    env = UAVPayloadVectorEnv(num_envs=8)
    assert isinstance(env._threads, ThreadChooser) and env.num_threads == 1  # adaptive, starts on one
    assert isinstance(UAVPayloadVectorEnv(num_envs=8, num_threads="auto")._threads, FixedThreads)
    assert UAVPayloadVectorEnv(num_envs=1)._threads.threads == 1  # nothing to split


def test_num_threads_can_be_set_after_construction_and_names_bad_values():
    env = UAVPayloadVectorEnv(num_envs=8)
    env.num_threads = 1
    assert env.thread_mode == 1 and isinstance(env._threads, FixedThreads) and env.num_threads == 1
    env.num_threads = "adaptive"
    assert env.thread_mode == "adaptive" and isinstance(env._threads, ThreadChooser)
    with pytest.raises(ValueError, match="'adaptive', 'auto' or an integer"):
        env.num_threads = "all"


def test_adaptive_respects_a_lowered_numba_thread_count():
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        env = UAVPayloadVectorEnv(num_envs=8)
    finally:
        numba.set_num_threads(before)
    assert env._threads.threads == 1  # nothing to choose: the process asked for one thread
