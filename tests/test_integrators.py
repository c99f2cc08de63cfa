import numpy as np
import pytest
from scipy.integrate import RK45, solve_ivp

from uav_payload_env import dynamics as dyn
from uav_payload_env.integrators import DP5_A, DP5_B, DP5_C, integrate_fixed, rk5_step
from uav_payload_env.params import UAVParams

P = UAVParams()


def test_tableau_is_scipys_dormand_prince():
    np.testing.assert_array_equal(DP5_A, RK45.A)
    np.testing.assert_array_equal(DP5_B, RK45.B)
    np.testing.assert_array_equal(DP5_C, RK45.C)
    assert RK45.order == 5


def test_exact_for_polynomials_up_to_degree_four():
    # x' = t^4 has x(h) = h^5 / 5: a fifth-order method integrates t^4 exactly (round-off only).
    x = rk5_step(lambda t, x: np.array([t**4]), 0.0, np.zeros(1), 0.7)
    assert x[0] == pytest.approx(0.7**5 / 5, rel=1e-14)


def forced_model(t, x):
    """Full model with time-varying thrust and torques, UAV drag and payload drag: exercises every term."""
    u = np.array(
        [
            P.hover_thrust * (1 + 0.2 * np.sin(2 * t)),
            0.05 * np.sin(3 * t),
            -0.04 * np.cos(2 * t),
            0.02,
        ]
    )
    d = np.concatenate([0.5 * np.array([np.cos(t), np.sin(t), 0.2]), 0.1 * np.array([1.0, -0.5, 0.0])])
    return dyn.state_derivative(t, x, u, d, P)


def test_observed_order_five_against_dop853():
    """Global error of fixed-step RK5 vs solve_ivp(DOP853, rtol = atol = 1e-13) at t = 2 s.

    Measured max-norm errors: 5.5e-8, 1.2e-9, 3.6e-11 for h = 0.02, 0.01, 0.005 s, all above the
    reference's own error (~1e-12, from the 1e-13 tolerances; at h = 0.0025 the ratio degrades
    because the errors reach it). The last halving is in the asymptotic regime, where the ratio is
    2^5 = 32 up to the h^6 term (a few percent at these steps): 32 +- 15%. The least-squares slope
    over the three steps is 5.3 (h = 0.02 is not yet asymptotic): 5 +- 0.5.
    """
    x0 = np.zeros(16)
    x0[3:8] = [0.1, -0.2, 0.3, 0.2, -0.1]
    x0[8:16] = [0.5, -0.3, 0.1, 0.4, 0.2, -0.3, 0.6, -0.4]
    t_final = 2.0
    ref = solve_ivp(forced_model, (0, t_final), x0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    steps = np.array([0.02, 0.01, 0.005])
    errors = []
    for h in steps:
        _, xs = integrate_fixed(forced_model, x0, t_final, h)
        errors.append(np.max(np.abs(xs[-1] - ref)))
    errors = np.array(errors)
    assert errors[-1] > 1e-11  # well above the reference's own error
    assert errors[-2] / errors[-1] == pytest.approx(32.0, rel=0.15)
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert slope == pytest.approx(5.0, abs=0.5)


def test_integrate_fixed_rejects_non_multiple():
    with pytest.raises(ValueError, match="multiple"):
        integrate_fixed(lambda t, x: x, np.ones(1), 1.0, 0.3)
