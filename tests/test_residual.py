"""Residual actions over the baselines (agents.residual)."""

import gymnasium as gym
import numpy as np
import pytest

import uav_payload_env  # noqa: F401
from agents.residual import ResidualWrapper, combine, residual_authority
from baselines.policy import BaselinePolicy
from uav_payload_env.actuators import ActuatorLimits, action_to_input


def run(env, act, steps=300):
    obs, _ = env.reset(seed=4)
    states, rewards = [], []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(act(obs))
        states.append(info["state"])
        rewards.append(r)
        if term or trunc:
            break
    return np.array(states), np.array(rewards)


@pytest.mark.parametrize("kind", ["dobc", "reference"])
def test_zero_residual_reproduces_the_baseline_exactly(kind):
    env_id = "UAVPayloadTurbulence-v0"
    res = ResidualWrapper(gym.make(env_id), kind, include_d_hat=True, include_base_action=True)
    s1, r1 = run(res, lambda obs: np.zeros(4))
    plain = gym.make(env_id)
    policy = BaselinePolicy(kind, plain)
    s2, r2 = run(plain, lambda obs: policy.predict(obs)[0])
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_array_equal(r1, r2)


def test_sum_is_saturated_not_only_the_residual():
    limits = ActuatorLimits()
    step = 0.5 * residual_authority(limits)
    u_base = np.array([-47.0, 1.9, -1.9, 0.0])  # near the limits
    action = combine(u_base, np.array([1.0, 1.0, -1.0, 5.0]), step, limits)
    u = action_to_input(action.astype(np.float64), limits)
    np.testing.assert_allclose(u, [-47.0 + step[0], 2.0, -2.0, step[3]], rtol=1e-6)
    action = combine(u_base, np.array([-1.0, 0.0, 0.0, 0.0]), step, limits)
    assert action_to_input(action.astype(np.float64), limits)[0] == pytest.approx(-48.0, rel=1e-6)


def test_residual_scale_is_a_fraction_of_authority():
    env = ResidualWrapper(gym.make("UAVPayload-v0"), "dobc", residual_scale=0.1)
    np.testing.assert_allclose(env.step_size, [2.375, 0.2, 0.2, 0.05])
    with pytest.raises(ValueError, match="residual_scale"):
        ResidualWrapper(gym.make("UAVPayload-v0"), "dobc", residual_scale=1.5)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0, 0]))


def test_observation_extras():
    env = ResidualWrapper(gym.make("UAVPayload-v0"), "dobc", include_d_hat=True, include_base_action=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (46,) and env.observation_space.contains(obs)
    for _ in range(300):
        obs, _, _, _, info = env.step(np.zeros(4))
    # d_hat of the UAV drag in x and y [N], against the applied drag (the observer lags ~0.2 s).
    np.testing.assert_allclose(obs[36:38], info["disturbance"][:2], atol=0.1)
    np.testing.assert_allclose(obs[42:46], env.command(np.zeros(4)), atol=1e-6)  # base command


@pytest.mark.parametrize("include_d_hat, include_rate", [(True, True), (True, False), (False, True)])
def test_compiled_extras_are_the_bits_of_augment_observation(include_d_hat, include_rate):
    """The batch's compiled extras (`residual._extras_into`) against `augment_observation` with the
    rate computed as the single-env path computes it: values beyond the +-100 clip, a NaN, episode
    starts (zero rate), over three calls (the previous d_hat carried)."""
    from agents.residual import ObservationExtras, augment_observation

    class _Base:  # the two attributes ObservationExtras reads
        d_hat = None

    rng = np.random.default_rng(0)
    base = _Base()
    extras = ObservationExtras(base, ActuatorLimits(), 0.01, include_d_hat, False, include_rate)
    previous = None
    for call in range(3):
        obs = rng.normal(size=(5, 36)).astype(np.float32)
        base.d_hat = rng.normal(scale=200.0 if call else 1.0, size=(5, 6))
        base.d_hat[1, 2] = np.nan
        starts = np.array([call == 0, False, True, False, False])
        got = extras(obs, starts)
        rate = None
        if include_rate:
            previous = base.d_hat.copy() if previous is None else previous
            rate = (base.d_hat - previous) / 0.01
            rate[starts] = 0.0
            previous = base.d_hat.copy()
        expected = augment_observation(obs, base.d_hat, None, None, include_d_hat, False, rate)
        assert got.dtype == expected.dtype and got.tobytes() == expected.tobytes(), call
