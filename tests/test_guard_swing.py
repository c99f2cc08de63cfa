"""The tilt and swing bounds hold at every RK5 substep, under adversarial actions.

Before the fix the bounds were checked only at the control instants, so a pumped payload crossed
the alpha = 90 deg singularity inside one control period (93.9 deg with a 0.1 m rod, 103.9 deg
with 0.02 m, 93.4 deg with ctrl_dt = 1 s). Here every substep is replayed one RK5 step at a time
(`step_single` with one substep from the previous state gives the same bits as the env's call
over all of them), so each state the integrator went on from is inspected, not only the last.
"""

import math

import gymnasium as gym
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import uav_payload_env  # noqa: F401
from uav_payload_env.env import TerminationReason, UAVPayloadEnv
from uav_payload_env.kernels.dynamics import STATUS_OK, STATUS_SWING, WORK_SHAPE, step_single

SIM_DT = 0.002
HALF_PI = math.pi / 2


def pumping_action(x: np.ndarray, gain: float, axis: int, direction: float, thrust: float) -> np.ndarray:
    """Pump the swing: a PD attitude loop tilting (roll for alpha, pitch for beta) towards
    +-gain * 0.9 rad with the sign of the swing rate, which feeds energy into the pendulum."""
    a = np.array([thrust, 0.0, 0.0, 0.0])
    target = direction * gain * 0.9 * math.copysign(1.0, x[14 + axis])
    torque = 4.0 * (target - x[3 + axis]) - 0.4 * x[11 + axis]  # [N m]
    a[1 + axis] = min(max(torque / 2.0, -1.0), 1.0)  # torque_max = 2 N m
    return a


def replay(env: UAVPayloadEnv, x_before: np.ndarray) -> list[np.ndarray]:
    """The unguarded substep states of the step the env just took from x_before."""
    work, out = np.empty(WORK_SHAPE), np.empty(16)
    winds = np.broadcast_to(env._winds, env._winds.shape).copy()
    p = env.params.as_array()
    x = x_before.copy()
    states = []
    for s in range(env.n_substeps):
        status = step_single(x, env.last_input, winds[s : s + 1], p, env.sim_dt, 1, work, out)
        if status != STATUS_OK:  # non-finite: the guarded kernel stopped here too
            break
        x = out.copy()
        states.append(x)
    return states


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    rod=st.floats(0.02, 5.0),
    n_substeps=st.sampled_from([1, 5, 10, 50, 250, 500]),  # ctrl_dt = 2 ms ... 1 s
    gain=st.floats(0.2, 1.0),
    axis=st.integers(0, 1),
    direction=st.sampled_from([1.0, -1.0]),
    alpha0=st.floats(-74.9, 74.9),
    rate0=st.floats(-200.0, 200.0),
)
def test_no_substep_state_reaches_the_swing_bound(rod, n_substeps, gain, axis, direction, alpha0, rate0):
    env = UAVPayloadEnv(wind="paper", ctrl_dt=n_substeps * SIM_DT, sim_dt=SIM_DT, params={"l": rod})
    x0 = np.zeros(16)
    x0[6 + axis], x0[14 + axis] = math.radians(alpha0), rate0
    env.reset(seed=0, options={"initial_state": x0})
    thrust = env.hover_action[0]
    for _ in range(150):
        x_before = env.state.copy()
        _, reward, terminated, _, info = env.step(pumping_action(x_before, gain, axis, direction, thrust))
        substeps = replay(env, x_before)
        accepted = []  # the env went on from the substeps up to the first out of bounds
        for x in substeps:
            if max(abs(x[6]), abs(x[7])) > env.max_swing or max(abs(x[3]), abs(x[4])) > env.max_tilt:
                break
            accepted.append(x)
        for x in accepted:
            assert max(abs(x[6]), abs(x[7])) < HALF_PI
        expected = accepted[-1] if accepted else x_before
        np.testing.assert_array_equal(info["state"], expected)
        assert max(abs(info["state"][6]), abs(info["state"][7])) <= env.max_swing
        assert math.isfinite(reward)
        if len(accepted) < env.n_substeps:
            assert terminated
        if terminated:
            break


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    rod=st.floats(0.02, 5.0),
    n_substeps=st.sampled_from([5, 50, 500]),
    gain=st.floats(0.2, 1.0),
)
def test_vector_env_states_stay_inside_the_swing_bound(rod, n_substeps, gain):
    """The batched kernel returns only states within the bounds, under the same pumping."""
    envs = gym.make_vec(
        "UAVPayload-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        ctrl_dt=n_substeps * SIM_DT,
        params={"l": rod},
    ).unwrapped
    envs.reset(seed=0)
    for _ in range(150):
        actions = np.stack([pumping_action(envs.states[i], gain, i, 1.0, envs.hover_action[0]) for i in range(2)])
        _, rewards, terminated, _, infos = envs.step(actions)
        assert np.all(np.abs(infos["state"][:, 6:8]) <= envs.max_swing)
        assert np.all(np.isfinite(rewards))
        if terminated.all():
            break


def test_a_fast_swing_stops_inside_the_control_period():
    """alpha 74.99 deg at 200 rad/s crosses 90 deg within one 2 ms substep: the step ends on the
    start state, with the swing termination."""
    env = UAVPayloadEnv(params={"l": 0.1})
    x0 = np.zeros(16)
    x0[6], x0[14] = math.radians(74.99), 200.0
    env.reset(seed=0, options={"initial_state": x0})
    _, _, terminated, _, info = env.step(env.hover_action)
    assert terminated and info["termination_reason"] is TerminationReason.PAYLOAD_SWING
    np.testing.assert_array_equal(info["state"], x0)


def test_kernel_status_names_the_swing_and_keeps_the_last_state_inside():
    from uav_payload_env.params import UAVParams

    p = UAVParams(l=0.1).as_array()
    x = np.zeros(16)
    x[6], x[14] = math.radians(70.0), 20.0  # crosses 75 deg after about 4 ms
    winds = np.zeros((50, 2, 3))
    u = np.array([-23.5, 0.0, 0.0, 0.0])
    out = np.empty(16)
    status = step_single(x, u, winds, p, SIM_DT, 50, np.empty(WORK_SHAPE), out, math.radians(60), math.radians(75))
    assert status == STATUS_SWING
    assert abs(out[6]) <= math.radians(75) and out[6] > x[6]
