"""The compiled kernels (``uav_payload_env.kernels``) against their readable NumPy versions.

The plant (``kernels.dynamics``): the structure of M(q) it relies on, accelerations, drag, one RK5
step, a 20 s mission, and the batched kernel. The step glue (``kernels.env_step``): action
scaling, observation, drag, termination and reward against ``actuators``, ``observation``,
``wind.drag`` and the formulas of the ``UAVPayloadEnv`` docstring.
"""

import math

import numpy as np
import pytest

from uav_payload_env import dynamics as dyn
from uav_payload_env.kernels import dynamics as comp
from uav_payload_env.params import UAVParams
from uav_payload_env.simulation import plant_step
from uav_payload_env.wind.drag import disturbance_forces

H = 0.002
# Random physical parameter sets (inertias in [0.03, 0.06] satisfy the triangle inequality).
PARAMS = [UAVParams()] + [
    UAVParams(
        m=rng.uniform(0.5, 5.0),
        I_xx=rng.uniform(0.03, 0.06),
        I_yy=rng.uniform(0.03, 0.06),
        I_zz=rng.uniform(0.03, 0.06),
        g=9.81,
        m_p=rng.uniform(0.05, 2.0),
        l=rng.uniform(0.3, 3.0),
        C_d_v=rng.uniform(0.0, 0.5),
        C_d_p=rng.uniform(0.0, 0.1),
    )
    for rng in [np.random.default_rng(s) for s in range(100, 104)]
]


@pytest.fixture(scope="module", autouse=True)
def compiled():
    comp.warmup()


def random_states(n, seed=0, angle=1.2):
    """q, qd, u, d with |theta|, |alpha| < 1.2 rad, away from the singularities at 90 deg."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(-angle, angle, 8)
        q[:3] = rng.uniform(-10, 10, 3)
        qd = rng.uniform(-3, 3, 8)
        u = np.array([rng.uniform(-40, 0), *rng.uniform(-2, 2, 3)])
        d = rng.uniform(-3, 3, 6)
        yield q, qd, u, d


def euler_rate_matrix(phi, theta):
    """W of omega = W (phi_dot, theta_dot, psi_dot), body rates from Euler rates (Eq. 6)."""
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    return np.array([[1.0, 0.0, -st], [0.0, cf, sf * ct], [0.0, -sf, cf * ct]])


def test_mass_matrix_structure_used_by_the_compiled_path():
    # Exact zeros and (m + m_p) I3 come from the generated code as literals; the other identities
    # are the same closed forms in another order: a few ulps of the entries (~1e-15).
    rot, rest = [3, 4, 5], [0, 1, 2, 6, 7]
    for p in PARAMS:
        for q, qd, *_ in random_states(20, seed=1):
            M = dyn.mass_matrix(q, p)
            np.testing.assert_array_equal(M[np.ix_(rot, rest)], 0.0)
            np.testing.assert_array_equal(M[np.ix_(rest, rot)], 0.0)
            np.testing.assert_array_equal(M[:3, :3], p.total_mass * np.eye(3))
            # Bc = m_p dr_p/d(alpha, beta), columns orthogonal with norms l and l c_alpha.
            # Central differences of Eq. 3 about the origin: truncation ~1e-13 l, round-off
            # ~1e-10 l (eps_machine l / 1e-6).
            ca = math.cos(q[6])
            Bc = M[:3, 6:]
            q_origin = np.concatenate([np.zeros(3), q[3:]])
            jac = np.column_stack(
                [
                    (dyn.payload_position(q_origin + e, p) - dyn.payload_position(q_origin - e, p)) / 2e-6
                    for e in 1e-6 * np.eye(8)[6:]
                ]
            )
            np.testing.assert_allclose(Bc, p.m_p * jac, rtol=0, atol=1e-9 * p.m_p * p.l)
            np.testing.assert_allclose(Bc.T @ Bc, (p.m_p * p.l) ** 2 * np.diag([1.0, ca**2]), rtol=0, atol=1e-14)
            D = M[6:, 6:]
            np.testing.assert_allclose(D, p.m_p * p.l**2 * np.diag([1.0, ca**2]), atol=1e-14)
            # Attitude: M_rot = W^T J W and h_rot = W^T (J dW/dt q_dot + omega x J omega).
            J = np.diag([p.I_xx, p.I_yy, p.I_zz])
            W = euler_rate_matrix(q[3], q[4])
            np.testing.assert_allclose(M[3:6, 3:6], W.T @ J @ W, rtol=0, atol=1e-15)
            eps = 1e-6
            W_dot = (
                euler_rate_matrix(q[3] + eps * qd[3], q[4] + eps * qd[4])
                - euler_rate_matrix(q[3] - eps * qd[3], q[4] - eps * qd[4])
            ) / (2 * eps)
            omega = W @ qd[3:6]
            h_rot = W.T @ (J @ W_dot @ qd[3:6] + np.cross(omega, J @ omega))
            # Central differences: truncation eps^2 |qd|^3 ~ 1e-11 and round-off 1e-16 / eps in
            # W_dot, times |J| |qd| <= 0.2: ~1e-11 on entries of order 0.1-1.
            np.testing.assert_allclose(dyn.bias_vector(q, qd, p)[3:6], h_rot, rtol=0, atol=1e-9)


def test_accelerations_equal_reference():
    # Both solve the same equations (LU of the 8 x 8 M against closed-form block elimination); the
    # difference is round-off ~ cond(M) eps, far inside 1e-12 of the largest acceleration.
    out = np.empty(8)
    worst = 0.0
    for i, p in enumerate(PARAMS):
        pa = p.as_array()
        for q, qd, u, d in random_states(200, seed=10 + i):
            ref = dyn.accelerations(q, qd, u, d, p)
            comp.accelerations_into(q, qd, u, d, pa, out)
            scale = np.abs(ref).max()
            np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * scale)
            worst = max(worst, np.abs(out - ref).max() / scale)
    assert worst < 1e-13  # measured ~2e-15


def test_drag_equals_reference():
    # Same formula in the same order: equal to the last ulp or two.
    rng = np.random.default_rng(3)
    out = np.empty(6)
    for p in PARAMS:
        for q, qd, *_ in random_states(50, seed=4):
            w_uav, w_payload = rng.uniform(-8, 8, 3), rng.uniform(-8, 8, 3)
            ref = disturbance_forces(q, qd, w_uav, w_payload, p)
            comp.drag_into(q, qd, w_uav, w_payload, p.as_array(), out)
            np.testing.assert_allclose(out, ref, rtol=1e-14, atol=1e-14 * np.abs(ref).max())


def random_plant_inputs(n, seed):
    rng = np.random.default_rng(seed)
    for q, qd, u, _ in random_states(n, seed=seed):
        yield np.concatenate([q, qd]), u, rng.uniform(-8, 8, 3), rng.uniform(-8, 8, 3)


def test_rk5_plant_step_equals_reference():
    # Six stages of round-off-level differences in the accelerations, times h: ~1e-16 relative.
    work = np.empty(comp.WORK_SHAPE)
    out = np.empty(16)
    for i, p in enumerate(PARAMS):
        pa = p.as_array()
        for x, u, w_uav, w_payload in random_plant_inputs(40, seed=20 + i):
            ref = plant_step(x, u, w_uav, w_payload, p, H)
            comp.rk5_plant_step(x, u, w_uav, w_payload, pa, H, work, out)
            np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
            in_place = x.copy()
            comp.rk5_plant_step(in_place, u, w_uav, w_payload, pa, H, work, in_place)
            np.testing.assert_array_equal(in_place, out)


def mission_inputs(t, p):
    """Open-loop input and winds: thrust around hover, small zero-mean torques, gusty wind."""
    u = np.array(
        [
            p.hover_thrust * (1 + 0.05 * math.sin(t)),
            2e-3 * math.cos(1.3 * t),
            -1.5e-3 * math.cos(0.7 * t),
            1e-3 * math.cos(0.5 * t),
        ]
    )
    w_uav = np.array([2.0 + math.sin(t), 1.0 + 0.5 * math.cos(0.8 * t), 0.2 * math.sin(1.7 * t)])
    return u, w_uav, 0.9 * w_uav


def test_twenty_second_mission_matches_reference():
    # 10,000 steps. Each step adds round-off ~1e-16 |x|; a perturbation of x0 grows by at most
    # ~2.5e3 over this flight (measured: 1e-10 in x0 -> 1e-7..2.5e-7 at 20 s), so even if every
    # step's error added up and grew maximally the paths would differ by 1e4 * 1e-16 * 2.5e3 = 2.5e-9
    # of |x|; errors of random sign add as sqrt(n), giving ~2.5e-11. 1e-9 of max|x| is the bound.
    # Measured: 1.4e-16 of max|x| (76 m of drift downwind).
    p = UAVParams()
    pa = p.as_array()
    x_ref = np.zeros(16)
    x_ref[2], x_ref[6], x_ref[15] = -10.0, 0.1, 0.2
    x_comp = x_ref.copy()
    work = np.empty(comp.WORK_SHAPE)
    for k in range(10_000):
        u, w_uav, w_payload = mission_inputs(k * H, p)
        x_ref = plant_step(x_ref, u, w_uav, w_payload, p, H)
        comp.rk5_plant_step(x_comp, u, w_uav, w_payload, pa, H, work, x_comp)
    assert np.abs(x_ref[:3]).max() > 10.0  # it flew somewhere
    assert max(abs(x_ref[4]), abs(x_ref[6])) < 1.0  # away from the singularities
    np.testing.assert_allclose(x_comp, x_ref, rtol=1e-9, atol=1e-9 * np.abs(x_ref).max())


def batch_inputs(n_env, n_substeps, seed):
    rng = np.random.default_rng(seed)
    X = np.empty((n_env, 16))
    U = np.empty((n_env, 4))
    P = np.array([PARAMS[i % len(PARAMS)].as_array() for i in range(n_env)])
    for i, (x, u, *_) in enumerate(random_plant_inputs(n_env, seed)):
        X[i], U[i] = x, u
    W = rng.uniform(-8, 8, (n_env, n_substeps, 2, 3))
    return X, U, W, P


def run_batch(X, U, W, P, n_substeps):
    out = np.empty_like(X)
    status = np.full(X.shape[0], -1, dtype=np.int8)
    comp.step_batch(X, U, W, P, H, n_substeps, out, status)
    return out, status


def test_step_batch_equals_step_single_and_reference():
    n_env, n_sub = 7, 5
    X, U, W, P = batch_inputs(n_env, n_sub, seed=30)
    out, status = run_batch(X, U, W, P, n_sub)
    np.testing.assert_array_equal(status, comp.STATUS_OK)
    work = np.empty(comp.WORK_SHAPE)
    for i in range(n_env):
        single = np.empty(16)
        assert comp.step_single(X[i], U[i], W[i], P[i], H, n_sub, work, single) == comp.STATUS_OK
        np.testing.assert_array_equal(out[i], single)  # same kernel: bit for bit
        p = PARAMS[i % len(PARAMS)]
        x = X[i]
        for s in range(n_sub):
            x = plant_step(x, U[i], W[i, s, 0], W[i, s, 1], p, H)
        np.testing.assert_allclose(out[i], x, rtol=1e-12, atol=1e-12 * np.abs(x).max())
    one, one_status = run_batch(X[:1], U[:1], W[:1], P[:1], n_sub)  # the serial path
    assert one_status[0] == comp.STATUS_OK
    np.testing.assert_array_equal(one[0], out[0])
    plant = comp.CompiledPlant()
    x_plant, plant_status = plant.step(X[3], U[3], W[3], P[3], H, n_sub)
    assert plant_status == comp.STATUS_OK
    np.testing.assert_array_equal(x_plant, out[3])
    X_in_place = X.copy()
    comp.step_batch(X_in_place, U, W, P, H, n_sub, X_in_place, status)
    np.testing.assert_array_equal(X_in_place, out)


def test_step_batch_reports_non_finite_states():
    n_env, n_sub = 7, 5
    X, U, W, P = batch_inputs(n_env, n_sub, seed=31)
    clean, _ = run_batch(X, U, W, P, n_sub)
    X[2, 11] = np.nan  # a NaN in the initial state
    W[5, 3, 1, 0] = np.inf  # an infinite wind at the fourth substep: non-finite from there on
    out, status = run_batch(X, U, W, P, n_sub)
    np.testing.assert_array_equal(status, [0, 0, 1, 0, 0, 1, 0])
    ok = status == comp.STATUS_OK
    np.testing.assert_array_equal(out[ok], clean[ok])
    np.testing.assert_array_equal(out[2], X[2])  # no finite state reached: left as given
    three_steps = np.empty(16)
    work = np.empty(comp.WORK_SHAPE)
    comp.step_single(X[5], U[5], W[5, :3], P[5], H, 3, work, three_steps)
    np.testing.assert_array_equal(out[5], three_steps)  # the last finite state


def test_step_kernels_reject_mismatched_shapes():
    X, U, W, P = batch_inputs(3, 2, seed=32)
    out, status = np.empty_like(X), np.empty(3, dtype=np.int8)
    with pytest.raises(ValueError, match="W must have shape"):
        comp.step_batch(X, U, W, P, H, 3, out, status)
    with pytest.raises(ValueError, match="winds must have shape"):
        comp.step_single(X[0], U[0], W[0], P[0], H, 3, np.empty(comp.WORK_SHAPE), out[0])


def test_action_to_input_into_equals_actuators():
    """Compiled clip-and-scale = actuators.action_to_input, for actions inside and outside the box
    and limits that are not the defaults (so a swapped thrust_min / thrust_max would show)."""
    from uav_payload_env.actuators import ActuatorLimits, action_to_input
    from uav_payload_env.kernels.env_step import action_to_input_into

    limits = ActuatorLimits(thrust_max=40.0, thrust_min=3.0, torque_max=(1.5, 2.5, 0.4))
    rng = np.random.default_rng(4)
    a, u = np.empty(4), np.empty(4)
    for action in rng.uniform(-1.5, 1.5, (50, 4)):
        assert action_to_input_into(action, limits.as_array(), a, u)
        np.testing.assert_array_equal(a, np.clip(action, -1.0, 1.0))
        # Same formula, evaluated in another order: equal to the last bits of the 48 N range.
        np.testing.assert_allclose(u, action_to_input(action, limits), rtol=0.0, atol=1e-13)
    assert not action_to_input_into(np.array([0.0, np.nan, 0.0, 0.0]), limits.as_array(), a, u)


def test_post_step_into_equals_the_readable_definitions():
    """Observation entries 0-28, drag, termination code and the four reward terms of one step
    against observation.build_observation, wind.drag.disturbance_forces and the docstring's
    reward r = -w_t ||e|| - w_s (alpha^2 + beta^2) - w_e ||a - a_hover||^2 - w_T [terminated]."""
    from uav_payload_env.config import RewardWeights
    from uav_payload_env.kernels.env_step import (
        BOUND_POSITION_ERROR,
        BOUND_SWING,
        BOUND_TILT,
        N_BOUNDS,
        REASON_CODES,
        post_step_into,
    )
    from uav_payload_env.observation import OBS_DIM, OBS_SCALE, build_observation

    params = UAVParams()
    weights = RewardWeights(tracking=1.5, swing=0.7, effort=0.02, termination=50.0)
    bounds = np.empty(N_BOUNDS)
    bounds[BOUND_TILT], bounds[BOUND_SWING], bounds[BOUND_POSITION_ERROR] = 1.0, 1.2, 2.0
    rng = np.random.default_rng(5)
    hover = np.array([-0.03, 0.0, 0.0, 0.0])
    for far in (False, True):  # within the position bound, then beyond it
        x = rng.normal(scale=0.3, size=16)
        ref = rng.normal(scale=0.3, size=(3, 3))
        if far:
            ref[0] += 3.0
        action = rng.uniform(-1, 1, 4)
        wind = rng.normal(size=(2, 3))
        obs, dist, terms = np.zeros(OBS_DIM, dtype=np.float32), np.empty(6), np.empty(4)
        code, error = post_step_into(
            x, ref, action, hover, wind, params.as_array(), weights.as_array(), bounds, comp.STATUS_OK,
            np.array(OBS_SCALE), obs, dist, terms,
        )  # fmt: skip
        expected_obs = build_observation(x, ref, action, np.zeros((2, 3)), 0.0)
        np.testing.assert_array_equal(obs[:29], expected_obs[:29])
        np.testing.assert_allclose(dist, disturbance_forces(x[:8], x[8:], wind[0], wind[1], params), rtol=1e-14)
        e = np.linalg.norm(ref[0] - x[:3])
        assert error == pytest.approx(e, rel=1e-15)
        assert REASON_CODES[code] == ("POSITION_ERROR" if far else "NONE")
        expected_terms = [
            -1.5 * min(e, 2.0),
            -0.7 * (x[6] ** 2 + x[7] ** 2),
            -0.02 * np.sum((action - hover) ** 2),
            -50.0 if far else 0.0,
        ]
        np.testing.assert_allclose(terms, expected_terms, rtol=1e-14)
    # Integration failures map to their reasons, whatever the position error.
    for status, reason in ((comp.STATUS_TILT, "TILT"), (comp.STATUS_SWING, "PAYLOAD_SWING"),
                           (comp.STATUS_NON_FINITE, "NON_FINITE")):  # fmt: skip
        code, _ = post_step_into(
            x, ref, action, hover, wind, params.as_array(), weights.as_array(), bounds, status,
            np.array(OBS_SCALE), obs, dist, terms,
        )  # fmt: skip
        assert REASON_CODES[code] == reason
        assert terms[3] == -50.0


def test_preview_into_equals_fill_preview_bit_for_bit():
    """The compiled preview (entries 29-35) from a reference grid against observation.fill_preview,
    including entries clipped at +-OBS_BOUND and a progress past 1."""
    from uav_payload_env.kernels.env_step import preview_into
    from uav_payload_env.observation import OBS_BOUND, OBS_DIM, fill_preview

    rng = np.random.default_rng(11)
    grid = rng.normal(scale=30.0, size=(80, 3, 3))
    grid[40, 0, 0] = 5 * OBS_BOUND
    steps = np.array([10, 25], dtype=np.int64)
    for k, progress in ((0, 0.0), (15, 0.3), (30, 1.7), (54, 250.0)):
        x = rng.normal(scale=20.0, size=16)
        compiled = np.zeros(OBS_DIM, dtype=np.float32)
        readable = np.zeros(OBS_DIM, dtype=np.float32)
        preview_into(compiled, x, grid, k, steps, progress)
        fill_preview(readable, x[:3], grid[k + steps, 0], progress)
        assert compiled.tobytes() == readable.tobytes()
