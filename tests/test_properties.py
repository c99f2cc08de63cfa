"""Property-based tests (hypothesis) over the public surface: valid input never yields a
non-finite observation, reward, command or metric; invalid input raises a clear ValueError that
names the bad argument; nothing hangs (each example is bounded in steps).

Example counts (max_examples) add up to 3,200 per run; CI runs them all."""

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import uav_payload_env  # noqa: F401
from baselines.controllers import ReferenceController
from uav_payload_env.bounds import MAX_DRAG_COEFFICIENT, MAX_ROD_LENGTH, MAX_WIND_SPEED
from uav_payload_env.env import UAVPayloadEnv
from uav_payload_env.metrics import tracking_metrics
from uav_payload_env.params import UAVParams
from uav_payload_env.wind.models import MIN_SCALE_LENGTH, make_wind


def COMMON(n):  # noqa: N802
    return settings(max_examples=n, deadline=None, suppress_health_check=[HealthCheck.too_slow])


any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
PARAM_FIELDS = ("m", "I_xx", "I_yy", "I_zz", "g", "m_p", "l", "C_d_v", "C_d_p")

_ENV = UAVPayloadEnv(wind="paper_plus_dryden")


@COMMON(600)
@given(field=st.sampled_from(PARAM_FIELDS), value=any_float)
def test_params_valid_or_named_error(field, value):
    try:
        p = UAVParams(**{field: value})
    except ValueError as exc:
        assert field in str(exc)
        maximum = {"l": MAX_ROD_LENGTH, "C_d_v": MAX_DRAG_COEFFICIENT, "C_d_p": MAX_DRAG_COEFFICIENT}.get(
            field, math.inf
        )
        assert not math.isfinite(value) or value <= 0 or value > maximum or field.startswith("I_")
    else:
        assert all(math.isfinite(v) for v in p.as_array())


@COMMON(800)
@given(action=hnp.arrays(np.float64, 4, elements=any_float), steps=st.integers(1, 5))
def test_env_actions(action, steps):
    env = _ENV
    env.reset(seed=0)
    if not np.all(np.isfinite(action)):
        with pytest.raises(ValueError, match="finite"):
            env.step(action)
        return
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(action)  # huge values are clipped
        assert np.all(np.isfinite(obs)) and math.isfinite(reward)
        assert np.all(np.abs(env.last_action) <= 1.0)
        if terminated:
            break


@COMMON(200)
@given(
    shape=st.sampled_from([(3,), (5,), (1, 4), (4, 1), (2, 2), ()]),
    dtype=st.sampled_from([np.float32, np.float64, np.int64]),
)
def test_env_action_shapes(shape, dtype):
    env = _ENV
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(shape, dtype=dtype))
    obs, *_ = env.step(np.zeros(4, dtype=dtype))  # any numeric dtype of the right shape works
    assert np.all(np.isfinite(obs))


@COMMON(500)
@given(
    q=hnp.arrays(np.float64, 8, elements=st.floats(-1.2, 1.2)),
    qd=hnp.arrays(np.float64, 8, elements=st.floats(-20, 20)),
    position=hnp.arrays(np.float64, 3, elements=st.floats(-50, 50)),
)
def test_reset_with_valid_initial_states(q, qd, position):
    env = _ENV
    x0 = np.concatenate([q, qd])
    x0[:3] = position
    if max(abs(x0[3]), abs(x0[4])) >= env.max_tilt or max(abs(x0[6]), abs(x0[7])) >= env.max_swing:
        with pytest.raises(ValueError, match="initial_state"):
            env.reset(seed=1, options={"initial_state": x0})
        return
    obs, _ = env.reset(seed=1, options={"initial_state": x0})
    for _ in range(3):
        obs, reward, terminated, _, _ = env.step(env.hover_action)
        assert np.all(np.isfinite(obs)) and math.isfinite(reward)
        if terminated:
            break


@COMMON(300)
@given(key=st.text(min_size=1, max_size=12), value=any_float)
def test_reset_options_unknown_or_bad(key, value):
    env = _ENV
    options = {key: value}
    if key in ("initial_state", "wind", "params", "trajectory"):
        with pytest.raises((ValueError, TypeError)):
            env.reset(seed=0, options=options)
    else:
        with pytest.raises(ValueError, match="available"):
            env.reset(seed=0, options=options)


@COMMON(300)
@given(
    velocity=hnp.arrays(np.float64, 3, elements=any_float),
    sigma=st.floats(-1, 5) | st.just(float("nan")),
    length=st.floats(-10, 500) | st.just(float("nan")),
)
def test_wind_settings(velocity, sigma, length):
    rng = np.random.default_rng(0)
    points = np.zeros((2, 3))
    try:
        wind = make_wind({"type": "constant", "velocity": velocity.tolist()})
    except ValueError as exc:
        assert "velocity" in str(exc)
        assert not np.all(np.isfinite(velocity)) or math.hypot(*velocity) > MAX_WIND_SPEED
    else:
        wind.reset(rng, 0.002)
        assert np.all(np.isfinite(wind.sample(0.0, points)))
    spec = {"type": "dryden", "sigmas": [sigma] * 3, "scale_lengths": [length] * 3, "airspeed": 5.0}
    try:
        wind = make_wind(spec)
    except ValueError as exc:
        assert "sigma" in str(exc) or "scale_length" in str(exc)  # sigmas <= 5 m/s: within the bound
        assert not (sigma >= 0 and length >= MIN_SCALE_LENGTH)
    else:
        wind.reset(rng, 0.002)
        for k in range(5):
            assert np.all(np.isfinite(wind.sample(k * 0.002, points)))


@COMMON(300)
@given(
    e=hnp.arrays(np.float64, (20, 3), elements=st.floats(-1e6, 1e6)),
    dt=st.floats(1e-4, 1.0),
)
def test_metrics_finite(e, dt):
    t = np.arange(20) * dt
    m = tracking_metrics(t, e)
    assert all(math.isfinite(v) and v >= 0 for v in m.values())
    bad = e.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="e"):
        tracking_metrics(t, bad)


@COMMON(200)
@given(
    x=hnp.arrays(np.float64, 16, elements=st.floats(-1e3, 1e3)),
    ref=hnp.arrays(np.float64, (3, 3), elements=st.floats(-1e3, 1e3)),
)
def test_controller_commands_finite_and_saturated(x, ref):
    ctrl = ReferenceController()
    x = x.copy()
    x[3:8] = np.clip(x[3:8], -1.4, 1.4)  # Euler and swing angles inside the coordinates' charts
    u = ctrl.control_law(x, ref, np.zeros(6))
    assert np.all(np.isfinite(u))
    assert np.all(u >= ctrl.limits.lower) and np.all(u <= ctrl.limits.upper)


def test_vector_env_rejects_garbage_rows():
    envs = gym.make_vec("UAVPayload-v0", num_envs=3, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    actions = np.zeros((3, 4))
    actions[1, 2] = np.inf
    with pytest.raises(ValueError, match="rows \\[1\\]"):
        envs.step(actions)
