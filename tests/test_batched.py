"""The compiled baselines (baselines/batched.py) against the readable NumPy equations of
tests/reference_controllers.py, and the one-environment classes against the batch.

Tolerances. The kernels and the reference evaluate the same equations; they differ only in the
order of floating-point operations (the 5 x 5 thrust solve is Gaussian elimination in the kernel
and LAPACK's blocked LU in numpy, the matrix products are summed in other orders, the observer's
Eq. 17 is regrouped as F z + G_x x + G_u (u - u*), numba's and numpy's tanh may differ in the
last bit). Each of those is a few ulps times the condition number
of the thrust system, below 1e2 for the tilts sampled here, so agreement to 1e-12 relative (or
1e-12 of the actuator range, absolute) leaves two orders of magnitude of margin.
"""

import math

import gymnasium as gym
import numpy as np
import pytest
import reference_controllers as reference

from baselines.batched import (
    N_GAIN_ENTRIES,
    BatchedDOBCController,
    BatchedObserver,
    BatchedReferenceController,
    control_law_batch,
    gains_as_array,
)
from baselines.controllers import (
    ActuatorLimits,
    ControllerGains,
    DOBCController,
    ReferenceController,
)
from baselines.kernels.control_law import _remainder_two_pi
from baselines.observer import DisturbanceObserver
from uav_payload_env.actuators import N_LIMITS
from uav_payload_env.params import UAVParams
from uav_payload_env.simulation import plant_step
from uav_payload_env.trajectories import paper_mission

P = UAVParams()
RTOL = 1e-12
ATOL = 1e-12 * ActuatorLimits().thrust_max  # 1e-12 of the actuator range [N]


def random_cases(rng, n):
    """States, references and estimates from hover to absurd: large tilts and swings, fast
    rotation, headings far outside (-pi, pi], references kilometres away, estimates at the
    observer's clip."""
    regime = rng.integers(0, 4, n)  # 0: near hover, 1: large angles, 2: fast, 3: absurd
    angle = np.choose(regime, [0.1, 1.3, 0.6, 1.0])[:, None]
    rate = np.choose(regime, [0.3, 2.0, 30.0, 5.0])[:, None]
    reach = np.choose(regime, [1.0, 5.0, 10.0, 1e3])[:, None]
    X = np.zeros((n, 16))
    X[:, :3] = rng.uniform(-5, 5, (n, 3))
    X[:, 3:8] = rng.uniform(-1, 1, (n, 5)) * angle
    X[:, 5] += 2 * np.pi * rng.integers(-3, 4, n)  # headings that the psi error must wrap
    X[:, 8:] = rng.normal(size=(n, 8)) * rate
    R = rng.normal(size=(n, 3, 3)) * reach[:, :, None]
    D = rng.uniform(-1, 1, (n, 6)) * np.choose(regime, [2.0, 20.0, 50.0, 100.0])[:, None]
    return X, R, D


def reference_loop(X, R, D, params=P, gains=None, limits=None, yaw=0.0):
    """The readable control law row by row: U (N, 4) and the attitude references (N, 3)."""
    gains, limits = gains or ControllerGains(), limits or ActuatorLimits()
    rows = [reference.control_law(x, r, d, params, gains, limits, yaw) for x, r, d in zip(X, R, D, strict=True)]
    return np.array([u for u, _ in rows]), np.array([a for _, a in rows])


def test_control_law_batch_equals_the_reference_control_law_row_by_row():
    rng = np.random.default_rng(1)
    X, R, D = random_cases(rng, 400)
    gains, lim = ControllerGains(), ActuatorLimits()
    U_ref, att_ref = reference_loop(X, R, D)
    att = np.empty((len(X), 3))
    U = control_law_batch(X, R, D, P.as_array(), gains_as_array(gains), lim.as_array(), 0.0, att)
    np.testing.assert_allclose(U, U_ref, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(att, att_ref, rtol=RTOL, atol=1e-14)
    # The cases cover unsaturated commands, both thrust bounds, the torque bounds and the tilt clip.
    inside = np.all((lim.lower < U) & (lim.upper > U), axis=1)
    assert 20 < inside.sum() < len(U) - 20
    assert np.any(U[:, 0] == -lim.thrust_max) and np.any(U[:, 0] == -lim.thrust_min)
    assert np.any(np.abs(U[:, 1:]) == lim.torque_max)
    assert np.any(np.isclose(np.abs(att[:, :2]), gains.max_tilt, rtol=1e-12))


def test_per_environment_params_yaw_and_other_gains_and_limits():
    rng = np.random.default_rng(2)
    n = 60
    X, R, D = random_cases(rng, n)
    gains = ControllerGains(kp1_active=(3.0, 40.0, 50.0, 10.0), kd4_passive=(0.5, 0.9), max_tilt=0.4)
    limits = ActuatorLimits(thrust_max=60.0, thrust_min=2.0, torque_max=(1.0, 1.5, 0.3))
    params = [P.replace(m=rng.uniform(1, 3), m_p=rng.uniform(0.1, 1), l=rng.uniform(0.5, 3), g=9.7) for _ in range(n)]
    yaw = rng.uniform(-4, 4, n)
    U_ref, att_ref = [], []
    for i in range(n):
        u, a = reference.control_law(X[i], R[i], D[i], params[i], gains, limits, yaw[i])
        U_ref.append(u)
        att_ref.append(a)
    att = np.empty((n, 3))
    P_rows = np.array([p.as_array() for p in params])
    U = control_law_batch(X, R, D, P_rows, gains_as_array(gains), limits.as_array(), yaw, att)
    np.testing.assert_allclose(U, np.array(U_ref), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(att, np.array(att_ref), rtol=RTOL, atol=1e-14)


def test_non_finite_states_take_the_same_guard_rails():
    """An infinite rate makes the solve non-finite: U1 falls back to hover thrust, as in the
    reference; NaN propagates to the torques in both."""
    X = np.zeros((3, 16))
    X[0, 8] = np.inf
    X[1, 13] = np.inf
    X[2, 3] = np.nan
    R, D = np.zeros((3, 3, 3)), np.zeros((3, 6))
    with np.errstate(invalid="ignore"):
        U_ref, _ = reference_loop(X, R, D)
    U = control_law_batch(X, R, D, P.as_array(), gains_as_array(ControllerGains()), ActuatorLimits().as_array())
    np.testing.assert_allclose(U, U_ref, rtol=RTOL, atol=ATOL)
    assert U[0, 0] == P.hover_thrust


def test_remainder_is_exactly_math_remainder():
    rng = np.random.default_rng(3)
    xs = np.concatenate(
        [
            rng.uniform(-50, 50, 2000),
            rng.normal(size=200) * 1e9,
            [0.0, -0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 2 * math.pi, 1e300, 5e-324],
            np.nextafter(math.pi, [0.0, 4.0]),
        ]
    )
    for x in xs:
        assert _remainder_two_pi(x) == math.remainder(x, 2 * math.pi), x


def test_observer_batch_equals_the_reference_observer():
    """Steps not a multiple of sim_dt (round(2.5) = 2 substeps), per-environment dt, the clip at
    max_estimate and the reset of a non-finite estimate."""
    rng = np.random.default_rng(4)
    n = 5
    batch = BatchedObserver(n, P, max_estimate=3.0)
    readable = [reference.Observer(P, max_estimate=3.0) for _ in range(n)]
    X = rng.normal(size=(n, 16)) * 0.1
    d0 = rng.uniform(-1, 1, (n, 6))
    batch.reset(X, d_hat0=d0)
    for i, s in enumerate(readable):
        s.reset(X[i], d0[i])
    np.testing.assert_allclose(batch.d_hat, [s.d_hat for s in readable], rtol=RTOL, atol=1e-13)
    dt = np.array([0.002, 0.005, 0.01, 0.0013, 0.02])
    for k in range(40):
        X = X + rng.normal(size=(n, 16)) * 0.02
        if k == 20:
            X[3, 9] = np.inf  # non-finite sample: that estimate restarts from 0
        U = P.hover_thrust * np.array([1, 0, 0, 0]) + rng.normal(size=(n, 4))
        D = batch.update(X, U, dt)
        with np.errstate(invalid="ignore"):  # the reference observer warns about the inf sample
            D_ref = np.array([s.update(X[i], U[i], dt[i]) for i, s in enumerate(readable)])
        np.testing.assert_allclose(D, D_ref, rtol=RTOL, atol=1e-12)
        if k == 20:
            np.testing.assert_array_equal(D[3], 0.0)
            X[3, 9] = 0.0
    assert np.any(np.abs(D) == 3.0)  # the clip was active


def test_partial_reset_only_touches_the_masked_environments():
    n = 4
    rng = np.random.default_rng(5)
    obs = BatchedObserver(n, P)
    obs.reset(rng.normal(size=(n, 16)))
    obs.update(rng.normal(size=(n, 16)), rng.normal(size=(n, 4)), 0.01)
    z, x, d = obs.z.copy(), obs.last_state.copy(), obs.d_hat
    mask = np.array([True, False, True, False])
    X0 = rng.normal(size=(n, 16))
    d0 = np.arange(6.0)
    obs.reset(X0, mask, d_hat0=d0)
    np.testing.assert_array_equal(obs.z[~mask], z[~mask])
    np.testing.assert_array_equal(obs.last_state[~mask], x[~mask])
    np.testing.assert_array_equal(obs.last_state[mask], X0[mask])
    np.testing.assert_allclose(obs.d_hat[mask], np.tile(d0, (2, 1)), atol=1e-13)
    assert not np.allclose(d[mask], obs.d_hat[mask])
    # An update restricted to a mask leaves the other rows alone too.
    z = obs.z.copy()
    D = obs.update(rng.normal(size=(n, 16)), rng.normal(size=(n, 4)), 0.01, mask=~mask)
    np.testing.assert_array_equal(obs.z[mask], z[mask])
    np.testing.assert_array_equal(obs.last_state[mask], X0[mask])
    np.testing.assert_allclose(D[mask], np.tile(d0, (2, 1)), atol=1e-13)
    assert np.all(obs.z[~mask] != z[~mask])


def test_dobc_batch_with_resets_at_different_times_equals_reference_controllers():
    """An autoresetting vector env: envs 0 and 2 restart mid-run (their clocks restart at 0; env 2
    without an initial state, so its observer starts from the first sample), env 3 is driven with
    an applied input that differs from the controller's output (a residual policy)."""
    n, dt = 4, 0.01
    rng = np.random.default_rng(6)
    batch = BatchedDOBCController(n, P, yaw_reference=0.2)
    readable = [reference.Controller(P, yaw_reference=0.2, observer=reference.Observer(P)) for _ in range(n)]
    X = rng.normal(size=(n, 16)) * 0.05
    batch.reset(X)
    for i, s in enumerate(readable):
        s.reset(X[i])
    t = np.zeros(n)
    mission = paper_mission()
    residual = np.array([[0, 0, 0, 0]] * 3 + [[-0.5, 0.01, -0.02, 0.0]])
    U = np.zeros((n, 4))
    for k in range(60):
        if k == 25:
            X0 = rng.normal(size=(n, 16)) * 0.05
            batch.reset(X0, np.array([True, False, False, False]))
            batch.reset(mask=np.array([False, False, True, False]))
            readable[0].reset(X0[0])
            readable[2].reset()
            t[[0, 2]] = 0.0
        R = np.stack([mission.evaluate(ti) for ti in t])
        applied = None
        if k % 3 == 2:
            applied = U + residual
        U = batch(t, X, R, applied_input=applied)
        U_ref = np.array([s(t[i], X[i], R[i], None if applied is None else applied[i]) for i, s in enumerate(readable)])
        np.testing.assert_allclose(U, U_ref, rtol=RTOL, atol=ATOL)
        np.testing.assert_allclose(batch.d_hat, [s.d_hat for s in readable], rtol=RTOL, atol=1e-11)
        np.testing.assert_allclose(
            batch.last_attitude_reference,
            [s.last_attitude_reference for s in readable],
            rtol=RTOL,
            atol=1e-14,
        )
        X = X + rng.normal(size=(n, 16)) * 0.01
        t = t + dt


def test_reference_batch_equals_reference_controllers():
    rng = np.random.default_rng(7)
    n = 8
    X, R, _ = random_cases(rng, n)
    batch = BatchedReferenceController(n, P)
    U_ref = []
    for i in range(n):
        s = reference.Controller(P)
        U_ref.append(s(0.0, X[i], R[i]))
    np.testing.assert_allclose(batch(0.0, X, R), np.array(U_ref), rtol=RTOL, atol=ATOL)


def test_closed_loop_batched_dobc_equals_four_reference_dobc_controllers():
    """Four copies of the plant in the paper's wind, different initial states, 2 s of the mission at
    ctrl_dt = 10 ms and sim_dt = 2 ms: once under the batch, once under four readable controllers."""
    n, sim_dt, ctrl_dt = 4, 0.002, 0.01
    substeps = round(ctrl_dt / sim_dt)
    wind = np.array(P.wind)
    rng = np.random.default_rng(8)
    X0 = np.zeros((n, 16))
    X0[:, :3] = rng.uniform(-0.5, 0.5, (n, 3))
    X0[:, 6:8] = rng.uniform(-0.2, 0.2, (n, 2))
    mission = paper_mission()

    def run(controller):
        X = X0.copy()
        commands, estimates = [], []
        for k in range(round(2.0 / ctrl_dt)):
            t = k * ctrl_dt
            U = controller(t, X, np.broadcast_to(mission.evaluate(t), (n, 3, 3)))
            commands.append(U)
            estimates.append(controller.d_hat)
            for i in range(n):
                for _ in range(substeps):
                    X[i] = plant_step(X[i], U[i], wind, wind, P, sim_dt)
        return np.array(commands), np.array(estimates), X

    class Loop:
        """The four readable controllers behind the batch's call signature."""

        def __init__(self):
            self.controllers = [
                reference.Controller(P, observer=reference.Observer(P, sim_dt=sim_dt)) for _ in range(n)
            ]
            for c, x0 in zip(self.controllers, X0, strict=True):
                c.reset(x0)

        def __call__(self, t, X, R):
            return np.array([c(t, x, r) for c, x, r in zip(self.controllers, X, R, strict=True)])

        @property
        def d_hat(self):
            return np.array([c.d_hat for c in self.controllers])

    batch = BatchedDOBCController(n, P, sim_dt=sim_dt)
    batch.reset(X0)
    U_batch, D_batch, X_batch = run(batch)
    U_loop, D_loop, X_loop = run(Loop())
    np.testing.assert_allclose(U_batch, U_loop, rtol=0, atol=1e-10)
    np.testing.assert_allclose(D_batch, D_loop, rtol=0, atol=1e-10)
    np.testing.assert_allclose(X_batch, X_loop, rtol=0, atol=1e-10)
    assert np.max(np.abs(D_batch[-1, :, :2])) > 0.3  # the observer did pick up the drag


def _law_args(n=3):
    return dict(
        X=np.zeros((n, 16)),
        R=np.zeros((n, 3, 3)),
        D_hat=np.zeros((n, 6)),
        params=P.as_array(),
        gains_array=gains_as_array(ControllerGains()),
        limits_array=ActuatorLimits().as_array(),
        yaw_reference=0.0,
        attitude_reference_out=np.empty((n, 3)),
    )


@pytest.mark.parametrize(
    "name, bad",
    [
        ("X", np.zeros((3, 15))),
        ("X", np.zeros(16)),
        ("R", np.zeros((3, 3))),
        ("R", np.zeros((2, 3, 3))),
        ("D_hat", np.zeros((3, 5))),
        ("params", np.zeros(8)),
        ("params", np.zeros((2, 9))),
        ("gains_array", np.zeros(N_GAIN_ENTRIES - 1)),
        ("limits_array", np.zeros(N_LIMITS + 1)),
        ("yaw_reference", np.zeros(2)),
        ("attitude_reference_out", np.empty((3, 2))),
        ("attitude_reference_out", np.empty((3, 3), dtype=np.float32)),
    ],
)
def test_control_law_batch_rejects_wrong_shapes(name, bad):
    args = _law_args()
    args[name] = bad
    with pytest.raises(ValueError, match=name):
        control_law_batch(**args)


def test_observer_and_controllers_reject_wrong_shapes():
    n = 3
    obs = BatchedObserver(n)
    X, U = np.zeros((n, 16)), np.zeros((n, 4))
    cases = [
        ("X0", lambda: obs.reset(np.zeros((n + 1, 16)))),
        ("mask", lambda: obs.reset(X, mask=np.ones(n))),
        ("mask", lambda: obs.reset(X, mask=np.ones(n + 1, dtype=bool))),
        ("d_hat0", lambda: obs.reset(X, d_hat0=np.zeros(5))),
        ("X_new", lambda: obs.update(np.zeros((n, 8)), U, 0.01)),
        ("U_applied", lambda: obs.update(X, np.zeros((n, 3)), 0.01)),
        ("dt", lambda: obs.update(X, U, np.full(n + 1, 0.01))),
        ("dt", lambda: obs.update(X, U, 0.0)),
        ("n_envs", lambda: BatchedObserver(0)),
        ("n_envs", lambda: BatchedDOBCController(2, observer=obs)),
    ]
    ctrl = BatchedDOBCController(n)
    ctrl.reset(X)
    R = np.zeros((n, 3, 3))
    cases += [
        ("X", lambda: ctrl(0.0, np.zeros((n, 15)), R)),
        ("R", lambda: ctrl(0.0, X, np.zeros((n, 3)))),
        ("t", lambda: ctrl(np.zeros(n + 1), X, R)),
        ("applied_input", lambda: ctrl(0.0, X, R, applied_input=np.zeros(4))),
        ("X0", lambda: ctrl.reset(np.zeros(16))),
        ("yaw_reference", lambda: BatchedReferenceController(n, yaw_reference=np.zeros(2))),
    ]
    for name, call in cases:
        with pytest.raises(ValueError, match=name):
            call()
    ctrl(0.0, X, R)
    with pytest.raises(ValueError, match="t must increase"):
        ctrl(0.0, X, R)


def test_one_environment_dobc_equals_the_batch_from_the_first_call_without_reset():
    """Both constructors reset, so a first call without reset() starts the observer from the first
    sample in both (it used not to in the one-environment class: a 6 N different first command).
    The one-environment class is the batch with N = 1, so the results are equal bit for bit."""
    rng = np.random.default_rng(9)
    one = DOBCController(P, yaw_reference=0.1)
    batch = BatchedDOBCController(1, P, yaw_reference=0.1)
    readable = reference.Controller(P, yaw_reference=0.1, observer=reference.Observer(P))
    mission = paper_mission()
    x = np.zeros(16)
    x[:3] = [0.5, -0.3, -1.0]
    x[8:11] = [0.4, -0.2, 0.1]
    u = np.zeros(4)
    for k in range(20):
        t = 0.01 * k
        r = mission.evaluate(t)
        applied = None if k % 4 != 3 else u + [-0.3, 0.01, 0.0, 0.0]  # a residual on the last command
        u = one(t, x, r, applied_input=applied)
        U = batch(t, x[None], r[None], applied_input=None if applied is None else applied[None])
        np.testing.assert_array_equal(u, U[0])
        np.testing.assert_array_equal(one.d_hat, batch.d_hat[0])
        np.testing.assert_array_equal(one.disturbance_estimate(t, x), batch.d_hat[0])
        np.testing.assert_array_equal(one.last_attitude_reference, batch.last_attitude_reference[0])
        np.testing.assert_allclose(u, readable(t, x, r, applied), rtol=RTOL, atol=ATOL)
        x = x + rng.normal(size=16) * 0.01
    assert np.max(np.abs(one.disturbance_estimate(t, x))) > 0.1  # a real estimate, not zeros


def test_one_environment_classes_are_the_batch_with_one_row():
    rng = np.random.default_rng(10)
    X, R, D = random_cases(rng, 20)
    gains = ControllerGains(kp3_passive=(2.0, 2.5), max_tilt=0.5)
    one = ReferenceController(P, gains, yaw_reference=0.3)
    att = np.empty((len(X), 3))
    U = control_law_batch(X, R, D, P.as_array(), gains_as_array(gains), ActuatorLimits().as_array(), 0.3, att)
    for i in range(len(X)):
        np.testing.assert_array_equal(one.control_law(X[i], R[i], D[i]), U[i])
        np.testing.assert_array_equal(one.last_attitude_reference, att[i])
    np.testing.assert_array_equal(one.disturbance_estimate(0.0, X[0]), np.zeros(6))

    obs, batch = DisturbanceObserver(P, max_estimate=5.0), BatchedObserver(1, P, max_estimate=5.0)
    obs.reset(X[0] * 0.01, d_hat0=D[0] * 0.01)
    batch.reset(X[:1] * 0.01, d_hat0=D[0] * 0.01)
    for k in range(1, 10):
        u = P.hover_thrust * np.array([1, 0, 0, 0]) + rng.normal(size=4)
        np.testing.assert_array_equal(
            obs.update(X[k] * 0.01, u, 0.005), batch.update(X[k : k + 1] * 0.01, u[None], 0.005)[0]
        )
        np.testing.assert_array_equal(obs.z, batch.z[0])
        np.testing.assert_array_equal(obs.d_hat, batch.d_hat[0])


def test_one_row_calls_in_the_calling_thread_equal_the_parallel_kernel_bit_for_bit():
    """A call that one block of rows would do skips the thread pool; the row code is the same, so
    each row alone equals that row of a many-row (parallel, with two or more numba threads) call."""
    rng = np.random.default_rng(11)
    n = 16
    X, R, D = random_cases(rng, n)
    args = (P.as_array(), gains_as_array(ControllerGains()), ActuatorLimits().as_array(), 0.2)
    att = np.empty((n, 3))
    U = control_law_batch(X, R, D, *args, att)
    for i in range(n):
        att_i = np.empty((1, 3))
        np.testing.assert_array_equal(
            control_law_batch(X[i : i + 1], R[i : i + 1], D[i : i + 1], *args, att_i), U[i : i + 1]
        )
        np.testing.assert_array_equal(att_i, att[i : i + 1])
    batch, singles = BatchedObserver(n, P), [BatchedObserver(1, P) for _ in range(n)]
    X0 = rng.normal(size=(n, 16)) * 0.1
    batch.reset(X0)
    for i, s in enumerate(singles):
        s.reset(X0[i : i + 1])
        s.z[:] = batch.z[i]  # the reset's product X0 L^T may round differently for 1 and 16 rows (BLAS)
    for _ in range(5):
        X1 = X0 + rng.normal(size=(n, 16)) * 0.02
        U_applied = P.hover_thrust * np.array([1, 0, 0, 0]) + rng.normal(size=(n, 4))
        D_batch = batch.update(X1, U_applied, 0.01)
        for i, s in enumerate(singles):
            np.testing.assert_array_equal(s.update(X1[i : i + 1], U_applied[i : i + 1], 0.01), D_batch[i : i + 1])
        X0 = X1


def test_baseline_policy_reads_its_settings_from_any_vector_env_or_refuses():
    """Built from a gymnasium or SB3 vector env, BaselinePolicy took the defaults (ctrl_dt 0.01,
    nominal parameters) in silence: evaluate_policy of DOBC on a ctrl_dt = 0.02, m_p = 0.8 env gave
    a return of -451.7 where the env's own settings give -157.5. Found by a black-box review
    (2026-12-19)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    from baselines.policy import BaselinePolicy

    kwargs = {"ctrl_dt": 0.02, "params": {"m_p": 0.8}}
    single = gym.make("UAVPayload-v0", **kwargs)
    sb3 = make_vec_env("UAVPayload-v0", n_envs=1, env_kwargs=kwargs)
    sync = gym.make_vec("UAVPayload-v0", 2, vectorization_mode="sync", **kwargs)
    for env in (single, sb3, sync):
        policy = BaselinePolicy("dobc", env)
        assert (policy.ctrl_dt, policy.params.m_p) == (0.02, 0.8), type(env).__name__
    returns = [evaluate_policy(BaselinePolicy("dobc", env), sb3, n_eval_episodes=1)[0] for env in (sb3, sb3.envs[0])]
    assert returns[0] == returns[1]
    mixed = gym.vector.SyncVectorEnv(
        [lambda: gym.make("UAVPayload-v0"), lambda: gym.make("UAVPayload-v0", ctrl_dt=0.02)]
    )
    with pytest.raises(ValueError, match=r"differ in \['ctrl_dt'\]"):
        BaselinePolicy("dobc", mixed)
    with pytest.raises(ValueError, match="cannot read ctrl_dt"):
        BaselinePolicy("dobc", object())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"ctrl_dt": float("nan")}, "ctrl_dt must be finite and > 0, got nan"),
        ({"ctrl_dt": -1}, "ctrl_dt must be finite and > 0, got -1"),
        ({"ctrl_dt": "0.01"}, "ctrl_dt must be a number"),
        ({"sim_dt": 0.003}, "must be a whole multiple of sim_dt"),
        ({"yaw_reference": float("nan")}, "yaw_reference must be finite"),
        ({"limits": "x"}, "limits must be an ActuatorLimits, got str"),
        ({"params": {"mass": 1.0}}, "mass"),
    ],
)
def test_baseline_policy_names_a_bad_setting(kwargs, match):
    from baselines.policy import BaselinePolicy

    with pytest.raises(ValueError, match=match):
        BaselinePolicy("dobc", **kwargs)


def test_baseline_policy_refuses_a_non_finite_observation():
    from baselines.policy import BaselinePolicy

    obs = np.zeros((3, 36))
    obs[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"observations must be finite: rows \[1\]"):
        BaselinePolicy("dobc").predict(obs)
    assert BaselinePolicy("dobc", params={"m_p": 1.0}).params.m_p == 1.0  # a dict, as the env takes


def test_baseline_policy_takes_the_settings_the_env_takes():
    # Regressions of the checks above, found by a review (2026-12-19): a float32 ctrl_dt (the
    # env takes it) failed the whole-multiple check of an absolute 1e-9.
    from baselines.policy import BaselinePolicy

    env = gym.make("UAVPayload-v0", ctrl_dt=np.float32(0.01))
    assert BaselinePolicy("dobc", env).ctrl_dt == pytest.approx(0.01)
