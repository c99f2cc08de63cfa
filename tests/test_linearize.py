import numpy as np
import pytest

from uav_payload_env.linearize import hover_point, linearize, numerical_jacobians
from uav_payload_env.params import UAVParams

PARAMS = [UAVParams(), UAVParams(m=1.3, m_p=0.9, l=0.7, I_xx=0.02, I_yy=0.05, I_zz=0.06, g=9.7)]


@pytest.mark.parametrize("p", PARAMS)
def test_closed_form_equals_numerical_jacobian(p):
    # Central differences with step 1e-6: truncation ~1e-12 and round-off ~1e-10 times the largest
    # derivative (1/I_xx ~ 50), so 1e-7 absolute.
    A, B_u, B_d = linearize(p)
    A_num, B_u_num, B_d_num = numerical_jacobians(p)
    np.testing.assert_allclose(A, A_num, atol=1e-7)
    np.testing.assert_allclose(B_u, B_u_num, atol=1e-7)
    np.testing.assert_allclose(B_d, B_d_num, atol=1e-7)


@pytest.mark.parametrize("p", PARAMS)
def test_equals_papers_section_2_3(p):
    m, mp, g, L = p.m, p.m_p, p.g, p.l
    mt = m + mp
    A_n = np.array(
        [
            [0, 0, 0, 0, -g * mt / m, 0, 0, g * mp / m],
            [0, 0, 0, g * mt / m, 0, 0, -g * mp / m, 0],
            [0] * 8,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            [0, 0, 0, g * mt / (m * L), 0, 0, -g * mt / (m * L), 0],
            [0, 0, 0, 0, g * mt / (m * L), 0, 0, -g * mt / (m * L)],
        ]
    )
    B_n = np.diag([1 / mt, 1 / p.I_xx, 1 / p.I_yy, 1 / p.I_zz])
    B_d_rows = np.array(
        [  # rows 9..16 of B_d as printed
            [1 / m, 0, 0, 0, 0, 0],
            [0, 1 / m, 0, 0, 0, 0],
            [0, 0, 1 / mt, 0, 0, 1 / mt],
            [0] * 6,
            [0] * 6,
            [0] * 6,
            [0, 1 / (L * m), 0, 0, -1 / (L * mp), 0],
            [-1 / (L * m), 0, 0, 1 / (L * mp), 0, 0],
        ]
    )
    A, B_u, B_d = linearize(p)
    np.testing.assert_array_equal(A[:8, :8], 0)
    np.testing.assert_array_equal(A[:8, 8:], np.eye(8))
    np.testing.assert_allclose(A[8:, :8], A_n, rtol=1e-15)
    np.testing.assert_array_equal(A[8:, 8:], 0)
    np.testing.assert_array_equal(B_u[:10], 0)
    np.testing.assert_allclose(B_u[10:14], B_n, rtol=1e-15)
    np.testing.assert_array_equal(B_u[14:], 0)
    np.testing.assert_array_equal(B_d[:8], 0)
    np.testing.assert_allclose(B_d[8:], B_d_rows, rtol=1e-15)


def test_hover_point():
    p = UAVParams()
    x, u, d = hover_point(p)
    assert u[0] == pytest.approx(-(p.m + p.m_p) * p.g)
    assert not x.any() and not d.any()


def test_disturbance_matrix_rank_is_five():
    # d_v,k and d_p,k enter only z_ddot, both through 1/(m + m_p): the linear model cannot tell them apart.
    _, _, B_d = linearize(UAVParams())
    assert np.linalg.matrix_rank(B_d) == 5
    np.testing.assert_array_equal(B_d[:, 2], B_d[:, 5])
