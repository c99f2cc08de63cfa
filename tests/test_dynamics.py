"""The nonlinear model against mathematics: the printed M and G, an independent symbolic
derivation, equilibria, invariants and small-oscillation frequencies."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import find_peaks
from symbolic_reference import lagrange_model

from uav_payload_env import dynamics as dyn
from uav_payload_env.integrators import integrate_fixed
from uav_payload_env.linearize import linearize
from uav_payload_env.params import UAVParams

P = UAVParams()
ROOT = Path(__file__).resolve().parents[1]


def random_states(n, seed=0, angle=1.2):
    """Random configurations away from the coordinate singularities |theta|, |alpha| = 90 deg."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(-angle, angle, 8)
        q[:3] = rng.uniform(-10, 10, 3)
        qd = rng.uniform(-3, 3, 8)
        u = np.array([rng.uniform(-40, 0), *rng.uniform(-2, 2, 3)])
        d = rng.uniform(-3, 3, 6)
        yield q, qd, u, d


def printed_mass_matrix(q, p):
    """M(q) exactly as printed in Section 2.2."""
    _, _, _, f, t, _, a, b = q
    sa, ca, sb, cb, sf, cf, st, ct = (
        math.sin(a),
        math.cos(a),
        math.sin(b),
        math.cos(b),
        math.sin(f),
        math.cos(f),
        math.sin(t),
        math.cos(t),
    )
    mt, mpl = p.m + p.m_p, p.m_p * p.l
    m55 = p.I_yy * cf**2 + p.I_zz * sf**2
    m56 = sf * cf * ct * (p.I_yy - p.I_zz)
    m66 = p.I_xx * st**2 + ct**2 * (p.I_yy * sf**2 + p.I_zz * cf**2)
    return np.array(
        [
            [mt, 0, 0, 0, 0, 0, -mpl * sa * sb, mpl * ca * cb],
            [0, mt, 0, 0, 0, 0, -mpl * ca, 0],
            [0, 0, mt, 0, 0, 0, -mpl * sa * cb, -mpl * ca * sb],
            [0, 0, 0, p.I_xx, 0, -p.I_xx * st, 0, 0],
            [0, 0, 0, 0, m55, m56, 0, 0],
            [0, 0, 0, -p.I_xx * st, m56, m66, 0, 0],
            [-mpl * sa * sb, -mpl * ca, -mpl * sa * cb, 0, 0, 0, mpl * p.l, 0],
            [mpl * ca * cb, 0, -mpl * sb * ca, 0, 0, 0, 0, mpl * p.l * ca**2],
        ]
    )


def test_mass_matrix_equals_printed():
    # Same closed form evaluated in a different order: agreement to a few ulps of the largest entry.
    for q, *_ in random_states(50):
        M = dyn.mass_matrix(q, P)
        np.testing.assert_allclose(M, printed_mass_matrix(q, P), rtol=0, atol=1e-14)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=0)
        assert np.all(np.linalg.eigvalsh(M) > 0)


def test_gravity_vector_equals_printed():
    for q, *_ in random_states(20, seed=1):
        G = dyn.bias_vector(q, np.zeros(8), P)  # h(q, 0) = G(q)
        a, b = q[6], q[7]
        g_printed = [
            0,
            0,
            -(P.m + P.m_p) * P.g,
            0,
            0,
            0,
            P.m_p * P.g * P.l * math.sin(a) * math.cos(b),
            P.m_p * P.g * P.l * math.cos(a) * math.sin(b),
        ]
        np.testing.assert_allclose(G, g_printed, rtol=0, atol=1e-13)


def test_generalized_forces_follow_eq_12():
    """Eqs. 12a-h (which are right; the printed E(q) has the wrong sign in its entry (8, 6))."""
    for q, _, u, d in random_states(20, seed=2):
        f, t, s, a, b = q[3], q[4], q[5], q[6], q[7]
        l = P.l
        expected = [
            (math.cos(f) * math.sin(t) * math.cos(s) + math.sin(f) * math.sin(s)) * u[0] + d[0] + d[3],
            (math.cos(f) * math.sin(t) * math.sin(s) - math.sin(f) * math.cos(s)) * u[0] + d[1] + d[4],
            math.cos(f) * math.cos(t) * u[0] + d[2] + d[5],
            u[1],
            u[2],
            u[3],
            -d[3] * l * math.sin(a) * math.sin(b) - d[4] * l * math.cos(a) - d[5] * l * math.sin(a) * math.cos(b),
            d[3] * l * math.cos(a) * math.cos(b) - d[5] * l * math.cos(a) * math.sin(b),
        ]
        np.testing.assert_allclose(dyn.generalized_forces(q, u, d, P), expected, rtol=1e-13, atol=1e-12)
    E = dyn.disturbance_matrix(np.array([0, 0, 0, 0, 0, 0, 0.3, 0.5]), P)
    assert E[7, 5] == pytest.approx(-P.l * math.cos(0.3) * math.sin(0.5))


def test_equations_of_motion_equal_independent_symbolic_derivation():
    """sympy.physics.mechanics (frames, points, bodies) vs the generated code from the Lagrangian.

    Both are exact symbolic results evaluated in float64 along different expression trees; the
    accelerations agree to round-off amplified by cond(M) (< 1e3 here), so 1e-10 relative.
    """
    reference = lagrange_model()
    for q, qd, u, d in random_states(40, seed=3):
        M_ref, forcing = reference(q, qd, u, d, P.as_array()[:7])
        np.testing.assert_allclose(dyn.mass_matrix(q, P), M_ref, rtol=0, atol=1e-13)
        qdd_ref = np.linalg.solve(M_ref, forcing)
        qdd = dyn.accelerations(q, qd, u, d, P)
        np.testing.assert_allclose(qdd, qdd_ref, rtol=1e-10, atol=1e-10 * np.abs(qdd_ref).max())


def test_generated_module_is_up_to_date():
    result = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "derive_model.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr


def test_hover_equilibrium():
    for psi in (0.0, 1.0):
        for pos in ((0, 0, 0), (3.0, -2.0, -5.0)):
            q = np.array([*pos, 0, 0, psi, 0, 0], dtype=float)
            qdd = dyn.accelerations(q, np.zeros(8), [P.hover_thrust, 0, 0, 0], np.zeros(6), P)
            np.testing.assert_allclose(qdd, 0.0, atol=1e-14)


def free_flight_initial_state():
    q0 = np.array([0, 0, 0, 0.2, -0.3, 0.5, 0.4, -0.3])
    qd0 = np.array([1.0, -0.5, 0.3, 1.5, 0.2, -0.4, 0.8, -0.6])
    return np.concatenate([q0, qd0])


def free_flight(h, t_final=10.0, params=P):
    u0, d0 = np.zeros(4), np.zeros(6)
    return integrate_fixed(
        lambda t, x: dyn.state_derivative(t, x, u0, d0, params),
        free_flight_initial_state(),
        t_final,
        h,
    )


def test_energy_and_horizontal_momentum_conserved_in_free_flight():
    """No thrust, no torque, no drag: T + U is conserved; x and y momentum too (no horizontal force).

    Measured relative energy drift over 10 s of tumbling (roll turns through > 14 rad) and payload
    swing: 1e-11 at h = 2 ms (round-off accumulated over 5000 steps) and 3e-10 at h = 20 ms
    (truncation, C h^5). The bound 1e-9 sits above both; a wrong term in the equations of motion
    drifts at O(1e-3) or more.
    """
    t, xs = free_flight(0.002)
    assert np.max(np.abs(xs[:, 4])) < 1.1 and np.max(np.abs(xs[:, 6])) < 1.1  # away from singularities
    assert np.ptp(xs[:, 3]) > 1.0 and np.ptp(xs[:, 5]) > 1.0  # it really tumbles
    e = np.array([dyn.energy(x[:8], x[8:], P) for x in xs])
    assert np.max(np.abs(e - e[0])) / np.max(np.abs(e)) < 1e-9
    momentum = np.array([dyn.mass_matrix(x[:8], P)[:2] @ x[8:] for x in xs])  # dL/d(x_dot, y_dot)
    assert np.max(np.abs(momentum - momentum[0])) < 1e-10  # round-off over 5000 steps


def measured_frequency(t, signal):
    peaks, _ = find_peaks(signal)
    assert len(peaks) >= 4
    # Sub-sample peak times by a parabola through the three samples around each peak.
    y0, y1, y2 = signal[peaks - 1], signal[peaks], signal[peaks + 1]
    shift = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    times = t[peaks] + shift * (t[1] - t[0])
    return 2 * math.pi / np.mean(np.diff(times))


def test_pendulum_period_with_immovable_uav():
    """A very heavy UAV (m = 1e6 kg) at hover thrust stays still: the payload is a simple pendulum.

    Amplitude 0.01 rad: the finite-amplitude correction to 2 pi sqrt(l/g) is theta0^2/16 = 6e-6,
    and the UAV's residual motion shifts omega by m_p / m = 4e-7; tolerance 1e-4.
    """
    heavy = UAVParams(m=1e6, I_xx=1e6, I_yy=1e6, I_zz=1e6)
    u = np.array([heavy.hover_thrust, 0, 0, 0])
    x0 = np.zeros(16)
    x0[6] = 0.01
    t, xs = integrate_fixed(lambda t, x: dyn.state_derivative(t, x, u, np.zeros(6), heavy), x0, 12.0, 0.002)
    omega = measured_frequency(t, xs[:, 6])
    assert omega == pytest.approx(math.sqrt(heavy.g / heavy.l), rel=1e-4)


def test_swing_mode_frequency_with_free_uav():
    """Free UAV at hover thrust, zero torques, small beta: the x-beta mode of A_n oscillates at
    sqrt(g (m + m_p) / (m l)), the eigenvalue of A_n. Amplitude 0.01 rad keeps nonlinear shifts
    below 1e-5; tolerance 1e-4."""
    u = np.array([P.hover_thrust, 0, 0, 0])
    x0 = np.zeros(16)
    x0[7] = 0.01
    t, xs = integrate_fixed(lambda t, x: dyn.state_derivative(t, x, u, np.zeros(6), P), x0, 12.0, 0.002)
    omega_expected = math.sqrt(P.g * (P.m + P.m_p) / (P.m * P.l))
    A, _, _ = linearize(P)
    eig = np.linalg.eigvals(A)
    assert np.max(np.abs(eig.imag)) == pytest.approx(omega_expected, rel=1e-12)
    assert measured_frequency(t, xs[:, 7]) == pytest.approx(omega_expected, rel=1e-4)
    assert np.max(np.abs(xs[:, 3:6])) < 1e-12  # attitude is not excited by the swing


def test_payload_kinematics():
    q = np.array([1.0, 2.0, 3.0, 0, 0, 0, 0.3, -0.4])
    qd = np.array([0.1, 0.2, 0.3, 0, 0, 0, 0.5, -0.7])
    r_p = dyn.payload_position(q, P)
    assert np.linalg.norm(r_p - q[:3]) == pytest.approx(P.l)
    h = 1e-6  # central difference of Eq. 3: error ~ h^2 l
    numeric = (dyn.payload_position(q + h * qd, P) - dyn.payload_position(q - h * qd, P)) / (2 * h)
    np.testing.assert_allclose(dyn.payload_velocity(q, qd, P), numeric, atol=1e-9)
    np.testing.assert_allclose(dyn.payload_position(np.zeros(8), P), [0, 0, P.l])  # hangs below (k down)


def test_thrust_direction_and_rotation():
    R = dyn.rotation_matrix(0.3, -0.2, 1.1)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(dyn.thrust_direction(np.zeros(8)), [0, 0, 1])
    # Pitch up (theta > 0) tilts the body k axis toward +i, so negative U1 pushes toward -i.
    assert dyn.thrust_direction(np.array([0, 0, 0, 0, 0.1, 0, 0, 0]))[0] > 0


def test_state_derivative_rejects_bad_shape():
    with pytest.raises(ValueError, match="shape"):
        dyn.state_derivative(0.0, np.zeros(15), np.zeros(4), np.zeros(6), P)
