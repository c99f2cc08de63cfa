"""The Gymnasium environment: API conformance, determinism, termination, bad input, baselines."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import uav_payload_env
from baselines import reproduce_paper
from baselines.policy import BaselinePolicy
from uav_payload_env.actuators import ActuatorLimits, action_to_input, input_to_action
from uav_payload_env.env import TerminationReason, UAVPayloadEnv
from uav_payload_env.observation import observation_to_state
from uav_payload_env.wrappers import TrackingMetrics

ENV_IDS = sorted(uav_payload_env.ENV_IDS)

# Warnings we accept from the checkers, and why:
ALLOWED_WARNINGS = (
    # check_env builds every render mode in metadata; "human" needs a display, and CI has none:
    # the renderer says so once and draws off-screen.
    "needs an interactive matplotlib backend",
)


def _unexpected(caught):
    return [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED_WARNINGS)]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped)
    assert _unexpected(caught) == []
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env.unwrapped, warn=True)
    assert _unexpected(caught) == []


def test_unknown_id_lists_available():
    with pytest.raises(ValueError, match="UAVPayload-v0"):
        uav_payload_env.make("UAVPayload-v9")


def rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, info))
        if term or trunc:
            break
    return out


def test_same_seed_same_episode_bit_for_bit():
    actions = np.random.default_rng(5).uniform(-0.05, 0.05, (60, 4)) + np.array([-0.03, 0, 0, 0])
    a = rollout(gym.make("UAVPayloadRandomized-v0"), 11, actions)
    b = rollout(gym.make("UAVPayloadRandomized-v0"), 11, actions)
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        for key in ("state", "reference", "disturbance", "wind", "input"):
            np.testing.assert_array_equal(ia[key], ib[key])
        assert ia["reward_terms"] == ib["reward_terms"]


def test_different_seeds_give_different_turbulence():
    env = gym.make("UAVPayloadTurbulence-v0")
    hover = env.unwrapped.hover_action
    winds = []
    for seed in (1, 2):
        env.reset(seed=seed)
        winds.append(np.array([env.step(hover)[4]["wind"][0] for _ in range(20)]))
    assert np.max(np.abs(winds[0] - winds[1])) > 0.05


def test_action_mapping_is_invertible_and_clipped():
    lim = ActuatorLimits()
    a = np.random.default_rng(0).uniform(-1, 1, (100, 4))
    np.testing.assert_allclose(input_to_action(action_to_input(a, lim), lim), a, atol=1e-14)
    np.testing.assert_allclose(action_to_input(np.array([-1.0, -1, -1, -1]), lim), [-0.5, -2, -2, -0.5])
    np.testing.assert_allclose(action_to_input(np.array([5.0, 1, 1, 1]), lim), [-48.0, 2, 2, 0.5])


def test_out_of_range_actions_are_clipped():
    env = UAVPayloadEnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([7.0, -3.0, 0.0, 2.0], dtype=np.float32))
    np.testing.assert_allclose(info["input"], action_to_input(np.array([1.0, -1.0, 0.0, 1.0]), env.limits))
    np.testing.assert_allclose(env.last_action, [1.0, -1.0, 0.0, 1.0])


@pytest.mark.parametrize(
    "action, match",
    [
        (np.zeros(3), "shape"),
        (np.zeros((2, 4)), "shape"),
        ([0.0, np.nan, 0, 0], "finite"),
        ([np.inf, 0, 0, 0], "finite"),
        (np.array(["1", "0", "0", "0"]), "real numbers"),  # numpy would parse the strings
        (None, "real numbers, got None"),  # numpy would read None as NaN
        ([None, 0.0, 0.0, 0.0], "real numbers"),
    ],
)
def test_bad_actions_raise(action, match):
    env = UAVPayloadEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"bogus": 1}, "available"),
        ({"initial_state": np.zeros(15)}, "initial_state"),
        ({"initial_state": np.full(16, np.nan)}, "initial_state"),
        ({"params": {"m_p": -1.0}}, "m_p"),
        ({"params": {"mass": 1.0}}, "available"),
        ({"wind": "hurricane"}, "paper"),
        ({"trajectory": "spiral"}, "figure_eight"),
    ],
)
def test_invalid_reset_options_raise(options, match):
    env = UAVPayloadEnv()
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"ctrl_dt": 0.003}, "multiple"),
        ({"sim_dt": -1.0}, "sim_dt"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"ctrl_dt": True}, "ctrl_dt must be a real number, got True"),
        ({"initial_noise": "0.1"}, "initial_noise must be a real number"),
        ({"max_swing": None}, "max_swing must be a real number"),
    ],
)
def test_invalid_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        UAVPayloadEnv(**kwargs)


def test_reset_options_apply_for_one_episode():
    env = UAVPayloadEnv()
    x0 = np.zeros(16)
    x0[:3] = [1.0, 2.0, -3.0]
    obs, info = env.reset(seed=0, options={"initial_state": x0, "params": {"m_p": 0.7}, "wind": "none"})
    np.testing.assert_array_equal(info["state"], x0)
    assert env.params.m_p == 0.7
    np.testing.assert_array_equal(info["wind"], 0.0)
    env.reset(seed=0)
    assert env.params.m_p == 0.4
    np.testing.assert_allclose(info["wind"], 0.0)
    np.testing.assert_allclose(env.wind_velocity[0], [2.0, 1.0, 0.0])


def _episode_length(env, **reset) -> tuple[int, float]:
    """Steps of hover actions until the episode ends (it must be truncated), and the last
    observation's progress entry (t / the episode's mission duration)."""
    env.reset(seed=0, **reset)
    hover = env.unwrapped.hover_action
    for n in range(1, 10_000):
        obs, _, terminated, truncated, _ = env.step(hover)
        if terminated or truncated:
            assert truncated and not terminated
            return n, float(obs[35])
    raise AssertionError("no time limit")


def _hover(duration: float) -> dict:
    return {"options": {"trajectory": {"type": "hover", "duration": duration}}}


def test_a_trajectory_given_at_reset_sets_that_episodes_time_limit():
    env = gym.make("UAVPayloadHover-v0", ctrl_dt=0.1, wind="none")  # a 10 s mission: 100 steps
    assert _episode_length(env, **_hover(3.0)) == (30, pytest.approx(1.0))
    assert _episode_length(env, **_hover(30.0)) == (300, pytest.approx(1.0))  # past the constructor's mission
    assert _episode_length(env) == (100, pytest.approx(1.0))
    capped = gym.make("UAVPayloadHover-v0", ctrl_dt=0.1, wind="none", max_episode_steps=50)
    assert _episode_length(capped, **_hover(3.0))[0] == 30
    assert _episode_length(capped, **_hover(30.0))[0] == 50


@pytest.mark.parametrize("noise", [5.3, 10.0, 1e9])
def test_initial_noise_that_can_start_beyond_the_tilt_or_swing_limits_is_refused(noise):
    # Angles are drawn within +-0.2 initial_noise rad; max_tilt is 60 deg = 1.047 rad.
    with pytest.raises(ValueError, match=rf"initial_noise={noise!r} .* must be below 5.24"):
        gym.make("UAVPayload-v0", initial_noise=noise)
    env = gym.make("UAVPayload-v0", initial_noise=5.2)  # just inside: every start within the limits
    for seed in range(50):
        state = env.reset(seed=seed)[1]["state"]
        assert max(abs(state[3]), abs(state[4])) < env.unwrapped.max_tilt


def test_domain_randomization_draws_per_episode():
    env = gym.make("UAVPayloadRandomized-v0").unwrapped
    masses = set()
    for seed in range(5):
        env.reset(seed=seed)
        assert 0.2 <= env.params.m_p <= 0.8 and 1.0 <= env.params.l <= 3.0
        masses.add(env.params.m_p)
    assert len(masses) == 5


def run_until_end(env, action, options=None, max_steps=500):
    obs, info = env.reset(seed=0, options=options)
    for _ in range(max_steps):
        obs, r, term, trunc, info = env.step(action)
        assert np.all(np.isfinite(obs)) and math.isfinite(r)
        if term:
            return info
    raise AssertionError("episode did not terminate")


def test_termination_tilt():
    env = UAVPayloadEnv()
    info = run_until_end(env, np.array([-0.03, 0.0, 1.0, 0.0]))  # full pitch torque
    assert info["termination_reason"] is TerminationReason.TILT
    assert info["reward_terms"]["termination"] == -100.0


def test_termination_payload_swing():
    env = UAVPayloadEnv()
    x0 = np.zeros(16)
    x0[6], x0[14] = math.radians(74.0), 3.0
    info = run_until_end(env, env.hover_action, {"initial_state": x0})
    assert info["termination_reason"] is TerminationReason.PAYLOAD_SWING


def test_termination_position_error():
    env = UAVPayloadEnv(trajectory="hover", wind="none")
    info = run_until_end(env, np.array([-1.0, 0, 0, 0]))  # idle rotors: the UAV falls
    assert info["termination_reason"] is TerminationReason.POSITION_ERROR
    assert info["position_error"] > 5.0


def test_termination_non_finite_keeps_observation_finite():
    env = UAVPayloadEnv()
    x0 = np.zeros(16)
    x0[11:14] = 1e6  # at the state bound: the Coriolis terms (omega^2 ~ 1e12) carry it beyond
    info = run_until_end(env, env.hover_action, {"initial_state": x0})
    assert info["termination_reason"] is TerminationReason.NON_FINITE
    assert np.all(np.isfinite(info["state"])) and np.max(np.abs(info["state"])) <= 1e6
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.hover_action)


def test_reward_is_the_sum_of_its_terms():
    env = UAVPayloadEnv()
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([0.1, 0.2, -0.1, 0.0]))
    assert r == pytest.approx(sum(info["reward_terms"].values()))
    assert info["reward_terms"]["tracking"] == pytest.approx(-info["position_error"])


def test_observation_inverts_to_state_and_reference():
    env = UAVPayloadEnv()
    obs, info = env.reset(seed=0)
    for _ in range(50):
        obs, _, _, _, info = env.step(env.hover_action + 0.01)
    state, reference, last = observation_to_state(obs)
    np.testing.assert_allclose(state, info["state"], rtol=1e-6, atol=1e-6)  # float32 rounding
    np.testing.assert_allclose(reference, info["reference"], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(last, env.last_action, atol=1e-7)


def test_render_rgb_array_and_record_video(tmp_path):
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(
        gym.make("UAVPayload-v0", render_mode="rgb_array"),
        str(tmp_path),
        episode_trigger=lambda e: True,
        video_length=10,
    )
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    for _ in range(12):
        env.step(env.unwrapped.hover_action)
    env.close()
    assert list(tmp_path.glob("*.mp4"))


class ConstantErrorEnv(gym.Env):
    """Reports a constant tracking error (3, 4, 0) m for 2 s at 0.01 s steps."""

    observation_space = gym.spaces.Box(-1, 1, (1,))
    action_space = gym.spaces.Box(-1, 1, (4,))

    def __init__(self):
        self.hover_action = np.zeros(4)
        self.last_action = np.zeros(4)
        self.t = 0.0

    def _info(self):
        ref = np.zeros((3, 3))
        ref[0] = [3.0, 4.0, 0.0]
        return {"time": self.t, "state": np.zeros(16), "reference": ref}

    def reset(self, seed=None, options=None):
        self.t = 0.0
        return np.zeros(1, np.float32), self._info()

    def step(self, action):
        self.t = round(self.t + 0.01, 10)
        self.last_action = np.asarray(action, float)
        return np.zeros(1, np.float32), 0.0, False, self.t >= 2.0 - 1e-9, self._info()


def test_tracking_metrics_hand_computed_constant_error():
    env = TrackingMetrics(ConstantErrorEnv())
    env.reset()
    done, info = False, {}
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(4))
        done = term or trunc
    # ||e|| = 5 m for 2 s: IAE = 10 m s, ISE = 50 m^2 s, ITAE = 5 * 2^2 / 2 = 10 m s^2, RMSE = 5 m.
    assert info["iae"] == pytest.approx(10.0, rel=1e-12)
    assert info["ise"] == pytest.approx(50.0, rel=1e-12)
    assert info["itae"] == pytest.approx(10.0, rel=1e-12)
    assert info["rmse"] == pytest.approx(5.0, rel=1e-12)
    assert info["failed"] == 0.0 and info["control_effort"] == 0.0


def test_tracking_metrics_streaming_equals_offline():
    from uav_payload_env.metrics import tracking_metrics

    env = TrackingMetrics(gym.make("UAVPayload-v0", max_episode_steps=300))
    policy = BaselinePolicy("reference", env)
    obs, info = env.reset(seed=0)
    times, errors = [info["time"]], [info["reference"][0] - info["state"][:3]]
    done = False
    while not done:
        action, _ = policy.predict(obs)
        obs, _, term, trunc, info = env.step(action)
        times.append(info["time"])
        errors.append(info["reference"][0] - info["state"][:3])
        done = term or trunc
    offline = tracking_metrics(np.array(times), np.array(errors))
    for key, value in offline.items():
        assert info[key] == pytest.approx(value, rel=1e-12)


@pytest.fixture(scope="module")
def baseline_episodes():
    out = {}
    for kind in ("reference", "dobc"):
        env = TrackingMetrics(gym.make("UAVPayload-v0"))
        policy = BaselinePolicy(kind, env)
        obs, _ = env.reset(seed=0)
        done = False
        while not done:
            action, _ = policy.predict(obs)
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
        out[kind] = info
    return out


def test_dobc_policy_completes_and_beats_reference(baseline_episodes):
    dobc, ref = baseline_episodes["dobc"], baseline_episodes["reference"]
    assert dobc["failed"] == 0.0 and dobc["episode_time"] == pytest.approx(20.0)
    for key in ("iae", "ise", "itae"):
        assert dobc[key] < ref[key]


def test_dobc_through_env_equals_reproduction_at_same_control_period(baseline_episodes):
    """Same mission, wind, model, RK5 step and 10 ms control period. The policy acts from the
    float32 observation (relative rounding 6e-8) instead of the float64 state, so the metrics
    agree to about 1e-6; tolerance 1e-4."""
    rows = reproduce_paper.metrics_rows(reproduce_paper.run(None, 0.002, 0.01))
    expected = {"reference": rows[0], "dobc": rows[1]}
    for kind, info in baseline_episodes.items():
        for key in ("IAE", "ISE", "ITAE"):
            assert info[key.lower()] == pytest.approx(expected[kind][key], rel=1e-4)


def test_env_arguments_are_the_configuration_builders():
    """UAVPayloadEnv spells its arguments out (its public signature) and hands them to
    EnvConfig.build, the one validation: the two signatures keep the same names and defaults."""
    import inspect

    from uav_payload_env.config import EnvConfig
    from uav_payload_env.vector_env import UAVPayloadVectorEnv

    env_parameters = dict(inspect.signature(UAVPayloadEnv.__init__).parameters)
    env_parameters.pop("self")
    env_parameters.pop("render_mode")
    build_parameters = inspect.signature(EnvConfig.build).parameters
    assert list(env_parameters) == list(build_parameters)
    for name, parameter in env_parameters.items():
        assert parameter.default == build_parameters[name].default, name
    # The vector env takes the same settings, through the same builder.
    envs = UAVPayloadVectorEnv(num_envs=2, ctrl_dt=0.02, max_swing=1.0)
    assert (envs.ctrl_dt, envs.n_substeps, envs.max_swing) == (0.02, 10, 1.0)
    with pytest.raises(TypeError):
        UAVPayloadVectorEnv(num_envs=2, no_such_setting=1)


def test_a_baseline_policy_reused_for_the_next_episode_starts_it_afresh():
    """Without episode_start, an observation with progress 0 (an episode's first) restarts the
    policy's row, so the same seed gives the same episode again (it did not: 0.891 against 0.958)."""
    from baselines.policy import BaselinePolicy
    from uav_payload_env.wrappers import TrackingMetrics

    env = TrackingMetrics(gym.make("UAVPayloadHover-v0"))
    policy = BaselinePolicy("dobc", env)
    results = []
    for _ in range(2):
        obs, _ = env.reset(seed=4)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
            done = terminated or truncated
        results.append((info["iae"], info["ise"], info["control_effort"]))
    assert results[0] == results[1]


def test_an_env_made_from_its_spec_is_the_same_env():
    """gym.make(env.spec) (how gymnasium's tools rebuild an env) added a TimeLimit at the
    constructor's mission: TimeLimit wrote max_episode_steps=1000 into the spec, so an episode of a
    20 s trajectory given at reset was cut at 10 s. Found by a black-box review (2026-12-19)."""
    made = gym.make("UAVPayloadHover-v0")
    assert made.spec.max_episode_steps is None
    again = gym.make(made.spec)
    assert str(again) == str(made)
    long = {"trajectory": {"type": "hover", "duration": 20.0}}
    lengths = []
    for env in (made, again):
        env.reset(seed=0, options=long)
        steps, done = 0, False
        while not done:
            _, _, terminated, truncated, _ = env.step(env.unwrapped.hover_action)
            steps, done = steps + 1, terminated or truncated
        lengths.append((steps, terminated))
    assert lengths[0] == lengths[1]
    assert gym.make(gym.make("UAVPayloadHover-v0", max_episode_steps=50).spec).spec.max_episode_steps == 50


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"limits": "x"}, "limits must be an ActuatorLimits, a dict of its fields or None, got str"),
        ({"limits": 0}, "limits must be an ActuatorLimits"),  # was silently the defaults
        ({"limits": {"bogus": 1}}, r"unknown actuator limits \['bogus'\]"),
        ({"reward_weights": [1, 2, 3]}, "reward_weights must be a RewardWeights"),
        ({"reward_weights": []}, "reward_weights must be a RewardWeights"),  # was silently the defaults
        ({"reward_weights": {"foo": 1}}, r"unknown reward weights \['foo'\]; available"),
    ],
)
def test_limits_and_reward_weights_of_the_wrong_kind_are_named(kwargs, match):
    # Found by a black-box review (2026-12-19): AttributeErrors ('saturate', 'as_array'), a raw
    # dataclass TypeError, and falsy values replaced by the defaults.
    with pytest.raises(ValueError, match=match):
        gym.make("UAVPayload-v0", **kwargs)
    env = gym.make("UAVPayload-v0", limits={"thrust_max": 40.0}, reward_weights={"swing": 1.0})
    assert env.unwrapped.limits.thrust_max == 40.0
