import math

import numpy as np
import pytest

from uav_payload_env import dynamics as dyn
from uav_payload_env.params import UAVParams
from uav_payload_env.wind import disturbance_forces, drag_force

P = UAVParams()


def test_no_force_when_moving_with_the_air():
    w = np.array([2.0, 1.0, -0.5])
    np.testing.assert_array_equal(drag_force(0.3, w, w), 0.0)


def test_hand_computed_at_hover_matches_papers_form():
    # At hover r_dot = 0: |w| = sqrt(5), d = 0.1875 sqrt(5) (2, 1, 0) = (0.8385, 0.4193, 0) N, which is
    # also what the printed Eq. 31 gives (v = r_dot + w = w).
    d = drag_force(P.C_d_v, np.array(P.wind), np.zeros(3))
    np.testing.assert_allclose(d, 0.1875 * math.sqrt(5) * np.array([2.0, 1.0, 0.0]), rtol=1e-15)
    assert d[0] == pytest.approx(0.83853, abs=1e-5)


def test_body_moving_in_still_air_is_slowed():
    # r_dot = (3, 0, -4) in still air: relative air (-3, 0, 4), |.| = 5, d = c 5 (-3, 0, 4): opposes motion.
    v = np.array([3.0, 0.0, -4.0])
    d = drag_force(0.1, np.zeros(3), v)
    np.testing.assert_allclose(d, [-1.5, 0.0, 2.0])
    assert d @ v < 0


def test_payload_drag_uses_payload_velocity():
    # UAV at rest, payload swinging at beta_dot = 1 rad/s with alpha = beta = 0: payload moves at (l, 0, 0).
    q = np.zeros(8)
    qd = np.zeros(8)
    qd[7] = 1.0
    d = disturbance_forces(q, qd, np.zeros(3), np.zeros(3), P)
    np.testing.assert_allclose(d[:3], 0.0)
    np.testing.assert_allclose(d[3:], [-P.C_d_p * P.l * P.l, 0.0, 0.0])
    np.testing.assert_allclose(dyn.payload_velocity(q, qd, P), [P.l, 0, 0])


def test_vectorised_shapes():
    w = np.ones((5, 3))
    assert drag_force(0.1, w, np.zeros((5, 3))).shape == (5, 3)
