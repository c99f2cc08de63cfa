"""Controllers of Section 3 and the paper's experiment (Section 4) on the nonlinear model."""

import math

import numpy as np
import pytest

from baselines.controllers import (
    ActuatorLimits,
    ControllerGains,
    DOBCController,
    ReferenceController,
)
from uav_payload_env import dynamics as dyn
from uav_payload_env.metrics import tracking_metrics
from uav_payload_env.params import UAVParams
from uav_payload_env.simulation import simulate
from uav_payload_env.trajectories import Hover, paper_mission
from uav_payload_env.wind.models import ConstantWind

P = UAVParams()


@pytest.fixture(scope="module")
def paper_runs():
    mission = paper_mission()
    return {
        "Reference": simulate(ReferenceController(P), mission, ConstantWind(P.wind), P),
        "Observed": simulate(DOBCController(P), mission, ConstantWind(P.wind), P),
    }


def test_hover_command_is_the_equilibrium_and_inside_the_limits():
    ctrl = ReferenceController(P)
    ctrl.reset()
    ref = np.zeros((3, 3))
    u = ctrl(0.0, np.zeros(16), ref)
    np.testing.assert_allclose(u, [P.hover_thrust, 0, 0, 0], atol=1e-12)
    lim = ctrl.limits
    assert lim.lower[0] < u[0] < lim.upper[0]  # no saturation at hover: 23.5 N of 48 N


def test_feedback_linearization_gives_the_commanded_active_accelerations():
    """Away from saturation, the model's q_ddot for the computed u equals eta_a in z, phi, theta, psi."""
    rng = np.random.default_rng(0)
    ctrl = ReferenceController(P)
    for _ in range(20):
        x = np.zeros(16)
        x[3:8] = rng.uniform(-0.15, 0.15, 5)
        x[8:16] = rng.uniform(-0.3, 0.3, 8)
        ref = np.zeros((3, 3))
        ref[0] = rng.uniform(-0.2, 0.2, 3)
        u = ctrl.control_law(x, ref, np.zeros(6))
        assert np.all(u > ctrl.limits.lower) and np.all(u < ctrl.limits.upper)
        qdd = dyn.accelerations(x[:8], x[8:], u, np.zeros(6), P)
        k = ctrl.gains
        eta_z = k.kp1_active[0] * math.tanh(k.kp2_active[0] * (ref[0, 2] - x[2])) + k.kd1_active[0] * math.tanh(
            k.kd2_active[0] * (-x[10])
        )
        assert qdd[2] == pytest.approx(eta_z, abs=1e-9)
        att_d = ctrl.last_attitude_reference
        e = att_d - x[3:6]
        eta = np.array(k.kp1_active[1:]) * np.tanh(np.array(k.kp2_active[1:]) * e) + np.array(
            k.kd1_active[1:]
        ) * np.tanh(np.array(k.kd2_active[1:]) * (-x[11:14]))
        np.testing.assert_allclose(qdd[3:6], eta, atol=1e-9)


def test_dobc_compensates_a_known_disturbance_at_hover():
    """Given d_hat equal to a steady horizontal drag on the UAV, the tilt reference cancels it:
    U1 u_x = m eta_x - d_x with eta = 0 gives a horizontal thrust of -d_x."""
    ctrl = ReferenceController(P)
    d_hat = np.array([0.8, 0.4, 0.0, 0.0, 0.0, 0.0])
    u = ctrl.control_law(np.zeros(16), np.zeros((3, 3)), d_hat)
    phi_d, theta_d, _ = ctrl.last_attitude_reference
    b = dyn.thrust_direction(np.array([0, 0, 0, phi_d, theta_d, 0, 0, 0]))
    np.testing.assert_allclose(u[0] * b[:2], -d_hat[:2], rtol=1e-9)


def test_guard_rails_saturate_instead_of_failing():
    ctrl = ReferenceController(P)
    ref = np.zeros((3, 3))
    ref[0] = [100.0, -100.0, -100.0]  # absurd reference: saturated tanh terms and tilt limit
    u = ctrl.control_law(np.zeros(16), ref, np.zeros(6))
    assert np.all(np.isfinite(u))
    assert np.all(u >= ctrl.limits.lower) and np.all(u <= ctrl.limits.upper)
    assert np.max(np.abs(ctrl.last_attitude_reference[:2])) <= ctrl.gains.max_tilt + 1e-12
    # Free fall commanded (eta_z = g): U1 would be 0; it is held at -thrust_min before Eq. 26 divides.
    ref = np.zeros((3, 3))
    ref[2, 2] = 50.0
    u = ctrl.control_law(np.zeros(16), ref, np.zeros(6))
    assert u[0] == pytest.approx(-ctrl.limits.thrust_min)
    x = np.zeros(16)
    x[4] = 1.5  # tilted 86 deg: cos(theta) small, the solve stays finite
    assert np.all(np.isfinite(ctrl.control_law(x, np.zeros((3, 3)), np.zeros(6))))


def test_invalid_configuration_rejected():
    with pytest.raises(ValueError, match="thrust"):
        ActuatorLimits(thrust_min=10.0, thrust_max=5.0)
    with pytest.raises(ValueError, match="kp1_active"):
        ControllerGains(kp1_active=(1.0, 2.0))
    with pytest.raises(ValueError, match="max_tilt"):
        ControllerGains(max_tilt=2.0)
    ctrl = ReferenceController(P)
    ctrl.reset()
    with pytest.raises(ValueError, match="shape"):
        ctrl(0.0, np.zeros(15), np.zeros((3, 3)))


def test_step_response_matches_the_gain_design():
    """Hover, then a 0.5 m climb step in still air: the z channel is an exactly linearized double
    integrator with omega_n = 2.5 rad/s, zeta = 1, so no overshoot and a 10-90% rise time of
    3.36 / omega_n = 1.34 s (tanh saturation is inactive for a 0.5 m step: K2 e < 0.53)."""
    ctrl = ReferenceController(P)
    r = simulate(ctrl, Hover((0.0, 0.0, -0.5), duration=6.0), ConstantWind((0, 0, 0)), P, x0=np.zeros(16))
    z = -r.x[:, 2]
    overshoot = (z.max() - 0.5) / 0.5
    t10 = r.t[np.argmax(z >= 0.05)]
    t90 = r.t[np.argmax(z >= 0.45)]
    assert overshoot < 0.005
    assert t90 - t10 == pytest.approx(3.36 / 2.5, rel=0.05)


def test_observed_beats_reference_on_the_paper_mission(paper_runs):
    metrics = {k: tracking_metrics(r.t, r.position_error) for k, r in paper_runs.items()}
    for key in ("iae", "ise", "itae"):
        assert metrics["Observed"][key] < metrics["Reference"][key]
    for r in paper_runs.values():
        assert r.status == "completed"
        assert np.degrees(np.max(np.abs(r.x[:, 6:8]))) < 60.0  # payload swing
        assert np.degrees(np.max(np.abs(r.x[:, 3:5]))) < 30.0  # tilt: nowhere near tipping over


def test_observer_estimates_uav_drag_in_steady_flight(paper_runs):
    """Final hold (t > 17 s): d_hat_v in x and y within 15% of the applied drag (issue criterion)."""
    r = paper_runs["Observed"]
    steady = r.t > 17.0
    for axis in (0, 1):
        applied = r.d[steady, axis]
        estimated = r.d_hat[steady, axis]
        assert np.max(np.abs(estimated - applied) / np.abs(applied)) < 0.15
