"""Tests of the tracking metrics (Eqs. 33-35) against hand-computed values, and streaming = batch."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from uav_payload_env.metrics import (
    METRIC_NAMES,
    MetricAccumulator,
    iae,
    ise,
    itae,
    max_error,
    mission_iae,
    rmse,
    tracking_metrics,
)

# Values that the trapezoidal rule computes exactly are compared to a few ulps of round-off.
EXACT = 1e-13


def test_constant_error_vector() -> None:
    # ||(3, 4, 0)|| = 5 over [0, 2]: IAE = 5 * 2, ISE = 25 * 2, ITAE = 5 * 2^2 / 2. All three
    # integrands are constant or linear in t, so the trapezoidal rule is exact on any grid.
    t = np.array([0.0, 0.3, 1.1, 2.0])
    e = np.tile([3.0, 4.0, 0.0], (4, 1))
    assert iae(t, e) == pytest.approx(10.0, rel=EXACT)
    assert ise(t, e) == pytest.approx(50.0, rel=EXACT)
    assert itae(t, e) == pytest.approx(10.0, rel=EXACT)
    assert rmse(t, e) == pytest.approx(5.0, rel=EXACT)
    assert max_error(e) == pytest.approx(5.0, rel=EXACT)


@pytest.mark.parametrize("n", [3, 11, 101, 1001])
def test_ramp_error(n: int) -> None:
    # e = t on [0, T], uniform spacing h = T / (n - 1). IAE = int t dt = T^2 / 2 exactly (linear
    # integrand). ISE = int t^2 dt = T^3 / 3 and ITAE = int t * t dt = T^3 / 3; their integrand has
    # constant second derivative 2, so the composite trapezoid error is exactly
    # (T / h) * h^3 / 12 * 2 = T h^2 / 6, an over-estimate (convex integrand).
    T = 4.0
    t = np.linspace(0.0, T, n)
    h = T / (n - 1)
    assert iae(t, t) == pytest.approx(T**2 / 2, rel=EXACT)
    assert ise(t, t) == pytest.approx(T**3 / 3 + T * h**2 / 6, rel=EXACT)
    assert itae(t, t) == pytest.approx(T**3 / 3 + T * h**2 / 6, rel=EXACT)
    assert rmse(t, t) == pytest.approx(math.sqrt((T**3 / 3 + T * h**2 / 6) / T), rel=EXACT)
    assert max_error(t) == T


def test_ramp_error_converges_to_integral() -> None:
    # With the error bound above, the fine-grid ISE is within T h^2 / 6 of T^3 / 3.
    T, n = 4.0, 100_001
    t = np.linspace(0.0, T, n)
    bound = T * (T / (n - 1)) ** 2 / 6
    assert abs(ise(t, t) - T**3 / 3) <= bound * (1 + 1e-6)
    assert abs(itae(t, t) - T**3 / 3) <= bound * (1 + 1e-6)


def test_itae_weights_time_from_start_of_record() -> None:
    t = np.linspace(0.0, 3.0, 31)
    e = np.sin(t) + 2.0
    t0 = 7.5
    # A record starting at t0 scores the same as the same errors recorded from 0: t - t0 weighting.
    # Shifting the grid changes the time differences by round-off only.
    shifted = tracking_metrics(t + t0, e)
    for name, value in tracking_metrics(t, e).items():
        assert shifted[name] == pytest.approx(value, rel=1e-12)
    # Hand check on two samples: e = 1 at t0 and t0 + 2; ITAE = int_0^2 s ds = 2.
    assert itae([t0, t0 + 2.0], [1.0, 1.0]) == pytest.approx(2.0, rel=EXACT)


def test_scalar_errors_use_absolute_value() -> None:
    t = np.array([0.0, 1.0, 3.0])
    e = np.array([-1.0, 2.0, -3.0])
    # Trapezoids: |e| = (1, 2, 3) -> 1 * 1.5 + 2 * 2.5 = 6.5.
    assert iae(t, e) == pytest.approx(6.5, rel=EXACT)
    # e^2 = (1, 4, 9) -> 1 * 2.5 + 2 * 6.5 = 15.5.
    assert ise(t, e) == pytest.approx(15.5, rel=EXACT)
    # (t - t0)|e| = (0, 2, 9) -> 1 * 1 + 2 * 5.5 = 12.
    assert itae(t, e) == pytest.approx(12.0, rel=EXACT)
    assert max_error(e) == 3.0
    assert tracking_metrics(t, e) == tracking_metrics(t, e[:, None])


def test_rmse_is_time_weighted() -> None:
    # Unequal spacing: error 1 on [0, 9] then a linear ramp to 3 on [9, 10].
    t = np.array([0.0, 9.0, 10.0])
    e = np.array([1.0, 1.0, 3.0])
    # ISE = 9 * 1 + 1 * (1 + 9) / 2 = 14 over 10 s.
    assert rmse(t, e) == pytest.approx(math.sqrt(1.4), rel=EXACT)


def test_tracking_metrics_collects_all() -> None:
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 10.0, 50))
    e = rng.normal(size=(50, 3))
    metrics = tracking_metrics(t, e)
    assert tuple(metrics) == METRIC_NAMES
    assert all(type(value) is float for value in metrics.values())
    assert metrics["iae"] == iae(t, e)
    assert metrics["ise"] == ise(t, e)
    assert metrics["itae"] == itae(t, e)
    assert metrics["rmse"] == rmse(t, e)
    assert metrics["max_error"] == max_error(e)


@pytest.mark.parametrize("shape", [(2000,), (2000, 3), (2000, 1)])
def test_streaming_equals_batch(shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(42)
    t = 3.0 + np.cumsum(rng.uniform(1e-3, 2e-2, shape[0]))  # non-uniform, starts at t0 != 0
    e = rng.normal(scale=0.5, size=shape)
    accumulator = MetricAccumulator()
    for time, error in zip(t, e, strict=True):
        accumulator.update(time, error)
    assert accumulator.n_samples == shape[0]
    streaming = accumulator.result()
    batch = tracking_metrics(t, e)
    assert tuple(streaming) == METRIC_NAMES
    # Both sum the same trapezoids (same arithmetic per term); numpy sums pairwise and the
    # accumulator in order, so over 2000 samples they differ by a few ulps of the total.
    for name in METRIC_NAMES:
        assert streaming[name] == pytest.approx(batch[name], rel=1e-12, abs=0.0), name


def test_accumulator_reset_and_prefix() -> None:
    accumulator = MetricAccumulator()
    for time in range(5):
        accumulator.update(float(time), 100.0)
    accumulator.reset()
    assert accumulator.n_samples == 0
    accumulator.update(10.0, (3.0, 4.0, 0.0))
    accumulator.update(12.0, (3.0, 4.0, 0.0))
    result = accumulator.result()
    expected = {"iae": 10.0, "ise": 50.0, "itae": 10.0, "rmse": 5.0, "max_error": 5.0}
    assert result == pytest.approx(expected, rel=EXACT)
    # result() does not consume the samples: more updates extend the same record.
    accumulator.update(13.0, (0.0, 0.0, 0.0))
    assert accumulator.result()["iae"] == pytest.approx(12.5, rel=EXACT)


@pytest.mark.parametrize(
    ("t", "e", "argument"),
    [
        (np.zeros((3, 2)), np.zeros(3), "t"),
        ([0.0], [1.0], "t"),
        ([0.0, np.nan, 2.0], [1.0, 1.0, 1.0], "t"),
        ([0.0, 1.0, 1.0], [1.0, 1.0, 1.0], "t"),
        ([0.0, 2.0, 1.0], [1.0, 1.0, 1.0], "t"),
        ([0.0, 1.0, 2.0], [1.0, 1.0], "e"),
        ([0.0, 1.0, 2.0], np.zeros((2, 3)), "e"),
        ([0.0, 1.0, 2.0], np.zeros((3, 2, 2)), "e"),
        ([0.0, 1.0, 2.0], np.zeros((3, 0)), "e"),
        ([0.0, 1.0, 2.0], [1.0, np.inf, 1.0], "e"),
        ([0.0, 1.0, 2.0], 1.0, "e"),
    ],
)
@pytest.mark.parametrize("function", [iae, ise, itae, rmse, tracking_metrics])
def test_invalid_batch_input(function, t, e, argument: str) -> None:
    with pytest.raises(ValueError, match=rf"^{argument} must"):
        function(t, e)


@pytest.mark.parametrize("e", [[], np.zeros((0, 3)), [1.0, np.nan], np.zeros((2, 2, 2)), 1.0])
def test_invalid_max_error_input(e) -> None:
    with pytest.raises(ValueError, match="^e must"):
        max_error(e)


def test_invalid_streaming_input() -> None:
    accumulator = MetricAccumulator()
    with pytest.raises(ValueError, match="at least 2 samples, got 0"):
        accumulator.result()
    accumulator.update(0.0, (1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="at least 2 samples, got 1"):
        accumulator.result()
    with pytest.raises(ValueError, match="^t must be strictly increasing"):
        accumulator.update(0.0, (1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="^t must be finite"):
        accumulator.update(np.inf, (1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="^e must keep the shape"):
        accumulator.update(1.0, (1.0, 2.0))
    with pytest.raises(ValueError, match="^e must be finite"):
        accumulator.update(1.0, (1.0, np.nan, 3.0))
    with pytest.raises(ValueError, match="^e must be a scalar or have shape"):
        accumulator.update(1.0, np.zeros((3, 1)))
    # A rejected sample leaves the accumulator unchanged.
    assert accumulator.n_samples == 1
    accumulator.update(1.0, (1.0, 2.0, 3.0))
    assert accumulator.result()["iae"] == pytest.approx(math.sqrt(14.0), rel=EXACT)


def test_mission_iae_hand_computed() -> None:
    # 3 m s flown in 2 s of a 10 s mission, error held at 5 m for the other 8 s: 3 + 5 * 8 = 43.
    assert mission_iae(3.0, 2.0, 10.0, 5.0) == pytest.approx(43.0, rel=EXACT)
    assert mission_iae(3.0, 10.0, 10.0, 5.0) == 3.0  # flown to the end: the flown IAE
    assert mission_iae(3.0, 12.0, 10.0, 5.0) == 3.0  # beyond the mission: nothing is added
    batch = mission_iae(np.array([3.0, 1.0]), np.array([2.0, 4.0]), np.array([10.0, 10.0]), np.array([5.0, 0.0]))
    np.testing.assert_allclose(batch, [43.0, 1.0], rtol=EXACT)


class CrashingEnv(gym.Env):
    """Constant error (3, 4, 0) m (||e|| = 5) at 0.01 s steps, terminated at t = 1 s of a 4 s
    mission; with a termination bound on the position error unless bound is None."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (4,))

    def __init__(self, bound):
        self.hover_action = np.zeros(4)
        self.last_action = np.zeros(4)
        self.mission_duration = 4.0
        if bound is not None:
            self.max_position_error = bound
        self.t = 0.0

    def _info(self):
        reference = np.zeros((3, 3))
        reference[0] = (3.0, 4.0, 0.0)
        return {"time": self.t, "state": np.zeros(16), "reference": reference}

    def reset(self, seed=None, options=None):
        self.t = 0.0
        return np.zeros(1, np.float32), self._info()

    def step(self, action):
        self.t = round(self.t + 0.01, 10)
        return np.zeros(1, np.float32), 0.0, self.t >= 1.0 - 1e-9, False, self._info()


@pytest.mark.parametrize("bound, expected", [(6.0, 5.0 + 6.0 * 3.0), (None, 5.0 + 5.0 * 3.0)])
def test_tracking_metrics_iae_mission_holds_the_bound_after_a_crash(bound, expected) -> None:
    from uav_payload_env.wrappers import TrackingMetrics

    env = TrackingMetrics(CrashingEnv(bound))
    env.reset()
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.zeros(4))
    # IAE = 5 m * 1 s; the 3 s not flown count at the 6 m bound (or at the last error, 5 m).
    assert info["iae"] == pytest.approx(5.0, rel=1e-12)
    assert info["iae_mission"] == pytest.approx(expected, rel=1e-12)


def test_iae_mission_same_in_single_and_vector_env() -> None:
    """Idle rotors: the UAV falls, the episode ends on the 5 m position-error bound long before
    the end of the 2 s hover; both envs add 5 m times the rest of the mission."""
    import uav_payload_env  # noqa: F401
    from uav_payload_env.vector_env import UAVPayloadVectorEnv
    from uav_payload_env.wrappers import EPISODE_METRIC_KEYS, TrackingMetrics

    kwargs = {"trajectory": {"type": "hover", "duration": 2.0}, "wind": "none"}
    idle = np.array([-1.0, 0.0, 0.0, 0.0])
    single = TrackingMetrics(gym.make("UAVPayloadHover-v0", **kwargs))
    single.reset(seed=0)
    terminated = False
    while not terminated:
        _, _, terminated, truncated, info = single.step(idle)
        assert not truncated
    assert info["episode_time"] < 2.0
    assert info["iae_mission"] == pytest.approx(info["iae"] + 5.0 * (2.0 - info["episode_time"]), rel=1e-12)
    envs = UAVPayloadVectorEnv(num_envs=2, **kwargs)
    envs.reset(seed=0)
    while True:
        _, _, term, _, infos = envs.step(np.tile(idle, (2, 1)))
        if term.any():
            break
    for key in EPISODE_METRIC_KEYS:
        assert infos[key][0] == pytest.approx(info[key], rel=1e-12), key


def test_episode_recorder_rows_are_independent_records() -> None:
    """Three rows started and advanced on different masks: each row equals the one-record
    accumulator fed the same samples, bit for bit (the same recorder underneath), and the
    episode metrics are the hand-computed ones."""
    from uav_payload_env.metrics import EPISODE_METRIC_KEYS, EpisodeRecorder

    recorder = EpisodeRecorder(3)
    singles = [MetricAccumulator() for _ in range(3)]
    rng = np.random.default_rng(3)
    t = np.array([0.0, 1.0, 2.0])
    swing_max = np.zeros(3)
    effort_total = np.zeros(3)
    everyone = np.ones(3, dtype=bool)
    norms = rng.uniform(0.0, 2.0, 3)
    swing = rng.uniform(0.0, 0.5, 3)
    recorder.start(everyone, t, norms, swing)
    swing_max[:] = swing
    for i in range(3):
        singles[i].update(t[i], norms[i])
    for _ in range(40):
        mask = rng.uniform(size=3) < 0.7
        t = t + np.where(mask, rng.uniform(0.01, 0.1, 3), 0.0)
        norms, swing, effort = rng.uniform(0.0, 2.0, 3), rng.uniform(0.0, 0.5, 3), rng.uniform(0.0, 1e-3, 3)
        recorder.add(mask, t, norms, swing, effort)
        swing_max[mask] = np.maximum(swing_max[mask], swing[mask])
        effort_total[mask] += effort[mask]
        for i in np.flatnonzero(mask):
            singles[i].update(t[i], norms[i])
    tracking = recorder.tracking()
    for i in range(3):
        for name, value in singles[i].result().items():
            assert tracking[name][i] == value, name
    terminated = np.array([True, False, True])
    episode = recorder.episode(terminated, mission_duration=100.0, held_error=5.0)
    assert tuple(episode) == EPISODE_METRIC_KEYS
    np.testing.assert_array_equal(episode["max_swing_deg"], np.degrees(swing_max))
    np.testing.assert_array_equal(episode["control_effort"], effort_total)
    np.testing.assert_array_equal(episode["episode_time"], t)
    np.testing.assert_array_equal(episode["failed"], [1.0, 0.0, 1.0])
    remaining = 100.0 - (t - recorder.t0)
    np.testing.assert_array_equal(episode["iae_mission"], tracking["iae"] + np.where(terminated, 5.0 * remaining, 0.0))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: iae([0, 1], ["1", "2"]), "e must be real numbers"),
        (lambda: iae(["0", "1"], [1, 2]), "t must be real numbers"),
        (lambda: iae([0, 1], [1j, 2]), "e must be real numbers, got an array of complex128"),
        (lambda: ise([0, 1], [1e200, 1e200]), "ise overflows float64"),
        (lambda: mission_iae(1.0, 1.0, float("nan"), 0.0), "mission_duration must be finite and >= 0"),
        (lambda: mission_iae(1.0, 1.0, 2.0, -1.0), "held_error must be finite and >= 0"),
        (lambda: mission_iae("1", 1.0, 2.0, 0.0), "iae_flown must be real numbers"),
    ],
)
def test_metric_inputs_that_are_not_real_numbers_or_overflow_are_named(call, match) -> None:
    # Found by a black-box review (2026-12-19): strings were parsed, a complex error gave float()'s
    # TypeError, ISE overflowed to inf with a RuntimeWarning, mission_iae took NaN and negatives.
    with pytest.raises(ValueError, match=match):
        call()
