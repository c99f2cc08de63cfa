"""MuJoCo, an independent simulator, flies the same UAV and payload as the project's model.

The project's plant (``simulation.plant_step``: the Lagrangian of Eqs. 3-13, RK5 at 2 ms, drag of
Eq. 31 sign corrected at every stage) and MuJoCo (its own recursive dynamics of a kinematic tree
in joint coordinates, quaternions for the free and ball joints, RK4) fly a 4 s open-loop flight
from the same state with the same inputs and winds. Their UAV positions, payload positions and
attitudes (rotation matrices) must agree.

The MuJoCo system:

- Frames. The project's inertial frame (i, j, k) has k down; MuJoCo's world has z up. The world is
  the project's frame turned by 180 deg about i: world = P @ project with P = diag(1, -1, -1), a
  proper rotation, so cross products map too. Gravity +g k becomes (0, 0, -g).
- UAV: a free body of mass m and principal inertia diag(I_xx, I_yy, I_zz), its centre of mass at
  the body origin. Its local frame is the project's body frame (b_i, b_j, b_k): R (Eq. 2) maps
  inertial to body components, so MuJoCo's body-to-world matrix is xmat = P R^T and R = xmat^T P.
- Payload: a child body on a ball joint at the UAV's centre of mass, its mass m_p at distance l along
  the child's z axis, with isotropic inertia PAYLOAD_INERTIA = 1e-13 kg m^2 about its own centre
  (MuJoCo needs a positive one, above mjMINVAL = 1e-15). It adds to the payload's m_p l^2 = 1.6 kg m^2
  about the joint. The payload position moves linearly with it, 1.8 m per kg m^2 over this flight,
  so 1e-13 biases it by 1.8e-13 m, the level of round-off (test_payload_inertia_bias_is_negligible).
- Inputs, held over each 2 ms control step as in the environments. U1: a MuJoCo motor on a site at
  the UAV origin with gear along the site's z axis (b_k), ctrl = U1. U2-U4 are generalized forces on
  (phi, theta, psi) (docs/model.md), so MuJoCo gets the body torque tau = W(phi, theta)^-T (U2, U3,
  U4), with omega_body = W (phi_dot, theta_dot, psi_dot) (Eqs. 5-7); phi and theta are read from
  MuJoCo's own xmat.
- Torque and drag are added to qfrc_passive in a passive callback (``mujoco.set_mjcb_passive``),
  which MuJoCo's RK4 calls at each of its four stages, from the stage's own attitude and velocities
  (``mj_objectVelocity`` at each body's centre of mass, ``mj_applyFT`` for J^T f). That is the
  project's choice too (the drag re-evaluated at every RK5 stage). ``xfrc_applied``, set once per
  ``mj_step``, would freeze them over a step and cut MuJoCo's order to one:
  test_mujoco_detects_drag_held_over_each_step shows that this error (1.8e-4 m in 1 s at 0.5 ms,
  halved at 0.25 ms) exceeds the tolerance.

Tolerance. The largest differences over the flight (command and figures in docs/model.md) are at
the level of round-off: MuJoCo (0.5 ms) against the project (2 ms) 1.9e-13 m (UAV), 4.1e-13 m
(payload), 2.7e-14 rad (attitude); MuJoCo at 0.5 ms against 0.25 ms 1.6e-13 m, 1.9e-13 m,
4.7e-14 rad; the project at 2 ms against 1 ms 1.0e-13 m, 1.3e-13 m, 3.5e-14 rad. MuJoCo's
truncation error is visible at larger steps only (1 ms: 2.4e-12 m, 2 ms: 3.5e-11 m against the
project, observed order 3.9: test_mujoco_rk4_truncation_is_fourth_order), so at 0.5 ms it is about
1e-13 m. For a method of order p >= 1 the error at step h is d(h, h/2) 2^p / (2^p - 1) <=
2 d(h, h/2), so the two simulators may differ by at most 2 (d_mujoco + d_project) plus the
payload-inertia bias: 8e-13 m for the payload, 1.6e-13 rad for the attitude. POSITION_TOL = 5e-12 m
and ATTITUDE_TOL = 1e-12 rad are six times these bounds, room for round-off on another CPU or
MuJoCo version; the convergence checks require each halving difference to be under a fifth of the
tolerance. The negative controls' largest position differences are 1.8e-4 m to 0.97 m, more than a
million tolerances.
"""

import math
import time

import numpy as np
import pytest

# Before 4.0 MuJoCo's RK4 integrates free and ball joint quaternions to second order only (a
# torque-free tumbling body: halving the step divides the change by 4, with 3.1.0, 3.14.0 and
# 3.17.0; this flight then differs from the project by 1.4e-6 m), which these tolerances reject.
mujoco = pytest.importorskip("mujoco", minversion="4.0")

from uav_payload_env.params import UAVParams  # noqa: E402
from uav_payload_env.simulation import plant_step  # noqa: E402
from uav_payload_env.state import ALPHA, ATT, ATT_RATES, BETA, N_STATE, POS, SWING, SWING_RATES, VEL  # noqa: E402

PARAMS = UAVParams()
CTRL_DT = 0.002  # inputs and winds held over each control step [s]
FLIGHT = 4.0  # [s]
PROJECT_DT = 0.002  # the paper's RK5 step [s]
MUJOCO_DT = 0.0005  # MuJoCo RK4 step [s]
PAYLOAD_INERTIA = 1e-13  # payload inertia about its own centre [kg m^2], see the module docstring
POSITION_TOL = 5e-12  # [m], see the module docstring
ATTITUDE_TOL = 1e-12  # [rad]
# Project inertial frame (k down) -> MuJoCo world (z up): 180 deg about i.
P = np.diag([1.0, -1.0, -1.0])


def flight_inputs(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(U1..U4) [N, N m], wind at the UAV and at the payload [m/s] (project frame) at time t."""
    u = np.array(
        [
            PARAMS.hover_thrust * (1.0 + 0.15 * math.sin(2.1 * t)),
            0.02 * math.sin(3.0 * t + 0.3),
            -0.015 * math.cos(2.3 * t),
            0.01 * math.sin(1.7 * t),
        ]
    )
    wind_uav = np.array([3.0 + math.sin(1.3 * t), -1.5 + 0.8 * math.cos(0.9 * t), 0.5 * math.sin(2.0 * t)])
    wind_payload = np.array([2.0 - 0.6 * math.cos(1.1 * t), 1.0 + 0.5 * math.sin(1.7 * t), -0.3])
    return u, wind_uav, wind_payload


def inertial_to_body(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = T_phi T_theta T_psi of Eq. 2, written out here, shape (3, 3)."""
    c, s = math.cos, math.sin
    t_psi = np.array([[c(psi), s(psi), 0.0], [-s(psi), c(psi), 0.0], [0.0, 0.0, 1.0]])
    t_theta = np.array([[c(theta), 0.0, -s(theta)], [0.0, 1.0, 0.0], [s(theta), 0.0, c(theta)]])
    t_phi = np.array([[1.0, 0.0, 0.0], [0.0, c(phi), s(phi)], [0.0, -s(phi), c(phi)]])
    return t_phi @ t_theta @ t_psi


def euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """W with omega_body = W (phi_dot, theta_dot, psi_dot) (Eqs. 5-7), shape (3, 3)."""
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    return np.array([[1.0, 0.0, -st], [0.0, cf, sf * ct], [0.0, -sf, cf * ct]])


def inverse_transpose_euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """W^-T: tau_body = W^-T (U2, U3, U4) has the virtual power of the generalized forces, shape (3, 3)."""
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    w_inv = np.array([[ct, sf * st, cf * st], [0.0, cf * ct, -sf * ct], [0.0, sf, cf]]) / ct
    return w_inv.T


def rod_direction(alpha: float, beta: float) -> np.ndarray:
    """Unit vector from the UAV to the payload (Eq. 3 divided by l), project frame."""
    return np.array([math.cos(alpha) * math.sin(beta), -math.sin(alpha), math.cos(alpha) * math.cos(beta)])


def rod_direction_rate(alpha: float, beta: float, alpha_dot: float, beta_dot: float) -> np.ndarray:
    """Time derivative of ``rod_direction``."""
    sa, ca, sb, cb = math.sin(alpha), math.cos(alpha), math.sin(beta), math.cos(beta)
    return np.array(
        [
            -sa * sb * alpha_dot + ca * cb * beta_dot,
            -ca * alpha_dot,
            -sa * cb * alpha_dot - ca * sb * beta_dot,
        ]
    )


# Tilted (about 25 deg), spinning about b_k (2.5 rad/s) with some nutation, climbing and drifting,
# the payload swinging (about 20 deg, up to 1 rad/s).
X0 = np.zeros(N_STATE)
X0[POS] = (0.5, -0.3, -10.0)
X0[ATT] = (0.3, -0.25, 0.6)
X0[SWING] = (0.35, -0.3)
X0[VEL] = (1.0, -0.5, 0.3)
X0[ATT_RATES] = np.linalg.solve(euler_rate_matrix(0.3, -0.25), [0.1, -0.1, 2.5])  # body rates [rad/s]
X0[SWING_RATES] = (-0.5, 0.8)


def project_observation(x: np.ndarray) -> np.ndarray:
    """(UAV position, payload position, R flattened) of a project state, shape (15,)."""
    payload = x[POS] + PARAMS.l * rod_direction(x[ALPHA], x[BETA])
    return np.concatenate([x[POS], payload, inertial_to_body(*x[ATT]).ravel()])


def project_flight(h: float, duration: float = FLIGHT) -> np.ndarray:
    """The project's plant (RK5 step h) over the flight, observed every CTRL_DT, shape (n + 1, 15)."""
    substeps = round(CTRL_DT / h)
    assert substeps >= 1 and math.isclose(substeps * h, CTRL_DT), "h must divide CTRL_DT"
    x = X0.copy()
    observed = [project_observation(x)]
    for k in range(round(duration / CTRL_DT)):
        u, wind_uav, wind_payload = flight_inputs(k * CTRL_DT)
        for _ in range(substeps):
            x = plant_step(x, u, wind_uav, wind_payload, PARAMS, h)
        observed.append(project_observation(x))
    return np.array(observed)


def mujoco_model(dt: float, payload_inertia: float = PAYLOAD_INERTIA) -> "mujoco.MjModel":
    """UAV (free body), payload (ball joint at the UAV's centre of mass) and thrust motor, RK4 at dt."""
    p = PARAMS
    xml = f"""
<mujoco model="uav_payload">
  <option timestep="{dt!r}" integrator="RK4" gravity="0 0 {-p.g!r}"/>
  <worldbody>
    <body name="uav">
      <freejoint/>
      <inertial pos="0 0 0" mass="{p.m!r}" diaginertia="{p.I_xx!r} {p.I_yy!r} {p.I_zz!r}"/>
      <site name="thrust"/>
      <body name="payload">
        <joint name="rod" type="ball"/>
        <inertial pos="0 0 {p.l!r}" mass="{p.m_p!r}"
                  diaginertia="{payload_inertia!r} {payload_inertia!r} {payload_inertia!r}"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="U1" site="thrust" gear="0 0 1 0 0 0"/>
  </actuator>
</mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def set_mujoco_state(model, data, x: np.ndarray) -> None:
    """MuJoCo's qpos, qvel for the project state x; the payload does not spin about the rod."""
    uav, payload = model.body("uav").id, model.body("payload").id
    phi, theta, psi = x[ATT]
    R = inertial_to_body(phi, theta, psi)
    data.qpos[0:3] = P @ x[POS]
    mujoco.mju_mat2Quat(data.qpos[3:7], (P @ R.T).ravel())
    # Ball joint: the child's z axis (where the payload sits) along the rod, in UAV body axes.
    mujoco.mju_quatZ2Vec(data.qpos[7:11], R @ rod_direction(x[ALPHA], x[BETA]))
    data.qvel[0:3] = P @ x[VEL]  # free joint: linear velocity in world axes
    data.qvel[3:6] = euler_rate_matrix(phi, theta) @ x[ATT_RATES]  # angular velocity in body axes
    mujoco.mj_kinematics(model, data)
    uav_to_world = data.xmat[uav].reshape(3, 3)
    payload_to_world = data.xmat[payload].reshape(3, 3)
    rod = rod_direction(x[ALPHA], x[BETA])
    rod_rate = rod_direction_rate(*x[SWING], *x[SWING_RATES])
    payload_omega_world = P @ np.cross(rod, rod_rate)
    # Ball joint: the child's angular velocity relative to the UAV, in the child's axes.
    data.qvel[6:9] = payload_to_world.T @ (payload_omega_world - uav_to_world @ data.qvel[3:6])
    mujoco.mj_forward(model, data)


def mujoco_observation(model, data) -> np.ndarray:
    """(UAV position, payload position, R flattened) in the project's frame, shape (15,)."""
    # After mj_step the positions derived from qpos are those of the last RK4 stage, not of qpos.
    mujoco.mj_kinematics(model, data)
    uav, payload = model.body("uav").id, model.body("payload").id
    R = data.xmat[uav].reshape(3, 3).T @ P
    return np.concatenate([P @ data.xipos[uav], P @ data.xipos[payload], R.ravel()])


def mujoco_flight(
    dt: float,
    duration: float = FLIGHT,
    torque: str = "euler",
    drag_sign: float = 1.0,
    drag_held: bool = False,
    payload_inertia: float = PAYLOAD_INERTIA,
) -> np.ndarray:
    """MuJoCo over the flight, observed every CTRL_DT, shape (n + 1, 15).

    Args:
        dt: MuJoCo's RK4 step [s], dividing CTRL_DT.
        duration: flight time [s].
        torque: "euler" applies tau = W^-T (U2, U3, U4) (the model); "body" applies (U2, U3, U4) as
            the body torque (a negative control).
        drag_sign: +1 the model's drag; -1 reversed (a negative control).
        drag_held: evaluate the drag once per mj_step from its initial velocities and apply it as
            xfrc_applied (a negative control), instead of at every RK4 stage.
        payload_inertia: the payload's inertia about its own centre [kg m^2].
    """
    model = mujoco_model(dt, payload_inertia)
    data = mujoco.MjData(model)
    uav, payload = model.body("uav").id, model.body("payload").id
    set_mujoco_state(model, data, X0)
    held = {}
    velocity = np.zeros(6)
    zero = np.zeros(3)

    def drag_world(m, d, body, c_d, wind):
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, body, velocity, 0)
        relative_air = wind - P @ velocity[3:]  # velocity = (angular, linear) at the centre of mass
        return P @ (drag_sign * c_d * math.sqrt(relative_air @ relative_air) * relative_air)

    def passive(m, d):
        u, wind_uav, wind_payload = held["inputs"]
        uav_to_world = d.xmat[uav].reshape(3, 3)
        R = uav_to_world.T @ P
        phi, theta = math.atan2(R[1, 2], R[2, 2]), -math.asin(R[0, 2])  # third column of Eq. 2
        tau = inverse_transpose_euler_rate_matrix(phi, theta) @ u[1:] if torque == "euler" else u[1:]
        force = zero if drag_held else drag_world(m, d, uav, PARAMS.C_d_v, wind_uav)
        mujoco.mj_applyFT(m, d, force, uav_to_world @ tau, d.xipos[uav], uav, d.qfrc_passive)
        if not drag_held:
            force = drag_world(m, d, payload, PARAMS.C_d_p, wind_payload)
            mujoco.mj_applyFT(m, d, force, zero, d.xipos[payload], payload, d.qfrc_passive)

    substeps = round(CTRL_DT / dt)
    assert substeps >= 1 and math.isclose(substeps * dt, CTRL_DT), "dt must divide CTRL_DT"
    observed = [mujoco_observation(model, data)]
    mujoco.set_mjcb_passive(passive)
    try:
        for k in range(round(duration / CTRL_DT)):
            held["inputs"] = flight_inputs(k * CTRL_DT)
            data.ctrl[0] = held["inputs"][0][0]
            for _ in range(substeps):
                if drag_held:
                    mujoco.mj_forward(model, data)
                    _, wind_uav, wind_payload = held["inputs"]
                    data.xfrc_applied[uav, :3] = drag_world(model, data, uav, PARAMS.C_d_v, wind_uav)
                    data.xfrc_applied[payload, :3] = drag_world(model, data, payload, PARAMS.C_d_p, wind_payload)
                mujoco.mj_step(model, data)
            observed.append(mujoco_observation(model, data))
    finally:
        mujoco.set_mjcb_passive(None)
    return np.array(observed)


def max_differences(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Largest UAV and payload position differences [m] and attitude difference [rad] over time."""
    uav = np.linalg.norm(a[:, 0:3] - b[:, 0:3], axis=1)
    payload = np.linalg.norm(a[:, 3:6] - b[:, 3:6], axis=1)
    # |R_a - R_b|_F = 2 sqrt(2) sin(angle / 2): well conditioned at small angles, unlike the trace.
    frobenius = np.linalg.norm(a[:, 6:] - b[:, 6:], axis=1)
    attitude = 2.0 * np.arcsin(np.minimum(frobenius / (2.0 * math.sqrt(2.0)), 1.0))
    return {"uav": float(uav.max()), "payload": float(payload.max()), "attitude": float(attitude.max())}


def within_tolerance(diff: dict[str, float], scale: float = 1.0) -> bool:
    """All three differences under scale times POSITION_TOL, POSITION_TOL, ATTITUDE_TOL (False for NaN)."""
    return bool(
        diff["uav"] <= scale * POSITION_TOL
        and diff["payload"] <= scale * POSITION_TOL
        and diff["attitude"] <= scale * ATTITUDE_TOL
    )


def show(label: str, diff: dict[str, float]) -> None:
    print(
        f"\n{label:<60} uav {diff['uav']:.2e} m  payload {diff['payload']:.2e} m  attitude {diff['attitude']:.2e} rad"
    )


@pytest.fixture(scope="module")
def flights() -> dict[str, np.ndarray]:
    start = time.perf_counter()
    runs = {
        "project": project_flight(PROJECT_DT),
        "project_half": project_flight(PROJECT_DT / 2),
        "mujoco": mujoco_flight(MUJOCO_DT),
        "mujoco_half": mujoco_flight(MUJOCO_DT / 2),
        "mujoco_double": mujoco_flight(2 * MUJOCO_DT),
        "mujoco_quadruple": mujoco_flight(4 * MUJOCO_DT),
    }
    print(f"\n{len(runs)} reference flights of {FLIGHT} s in {time.perf_counter() - start:.1f} s")
    return runs


def test_mujoco_starts_in_the_project_state():
    # The frame, quaternion and joint-velocity mapping of set_mujoco_state, checked through MuJoCo's
    # own kinematics: positions and velocities of both bodies, and the attitude.
    model = mujoco_model(MUJOCO_DT)
    data = mujoco.MjData(model)
    set_mujoco_state(model, data, X0)
    np.testing.assert_allclose(model.body_mass[1:], [PARAMS.m, PARAMS.m_p], rtol=1e-15)
    np.testing.assert_allclose(mujoco_observation(model, data), project_observation(X0), rtol=0, atol=1e-14)
    velocity = np.zeros(6)
    payload_velocity = X0[VEL] + PARAMS.l * rod_direction_rate(*X0[SWING], *X0[SWING_RATES])
    for body, expected in (("uav", X0[VEL]), ("payload", payload_velocity)):
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, model.body(body).id, velocity, 0)
        np.testing.assert_allclose(P @ velocity[3:], expected, rtol=0, atol=1e-14)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, model.body("uav").id, velocity, 1)
    np.testing.assert_allclose(velocity[:3], euler_rate_matrix(*X0[ATT][:2]) @ X0[ATT_RATES], rtol=0, atol=1e-14)


def test_flight_is_demanding(flights):
    # Not a hover: the comparison covers tilt, spin, swing, and travel through changing wind.
    project = flights["project"]
    R = project[:, 6:].reshape(-1, 3, 3)
    tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1.0, 1.0)))
    swing = np.degrees(
        np.arccos(np.clip(np.einsum("ni,ni->n", R[:, 2], project[:, 3:6] - project[:, 0:3]) / PARAMS.l, -1, 1))
    )
    travel = np.linalg.norm(project[-1, 0:3] - project[0, 0:3])
    heading_change = np.abs(np.unwrap(np.arctan2(R[:, 0, 1], R[:, 0, 0]))[-1] - math.atan2(R[0, 0, 1], R[0, 0, 0]))
    print(
        f"\nmax tilt {tilt.max():.0f} deg, max rod angle to b_k {swing.max():.0f} deg, "
        f"travel {travel:.1f} m, heading change {heading_change:.1f} rad"
    )
    assert tilt.max() > 20.0
    assert swing.max() > 20.0
    assert heading_change > 5.0
    assert travel > 2.0


def test_project_rk5_converged(flights):
    diff = max_differences(flights["project"], flights["project_half"])
    show(f"project RK5 {PROJECT_DT * 1e3:g} ms vs {PROJECT_DT * 5e2:g} ms", diff)
    assert within_tolerance(diff, scale=0.2)


def test_mujoco_rk4_converged(flights):
    diff = max_differences(flights["mujoco"], flights["mujoco_half"])
    show(f"MuJoCo RK4 {MUJOCO_DT * 1e3:g} ms vs {MUJOCO_DT * 5e2:g} ms", diff)
    assert within_tolerance(diff, scale=0.2)


def test_mujoco_agrees_with_project(flights):
    diff = max_differences(flights["mujoco"], flights["project"])
    show(f"MuJoCo {MUJOCO_DT * 1e3:g} ms vs project {PROJECT_DT * 1e3:g} ms", diff)
    show(
        f"MuJoCo {MUJOCO_DT * 5e2:g} ms vs project {PROJECT_DT * 1e3:g} ms",
        max_differences(flights["mujoco_half"], flights["project"]),
    )
    assert within_tolerance(diff)


def test_mujoco_rk4_truncation_is_fourth_order(flights):
    # At 0.5 ms both simulators are at round-off; at 1 and 2 ms MuJoCo's truncation error shows, and
    # halving the step divides it by about 2^4 (a MuJoCo before 4.0 gives 2^2).
    coarse = max_differences(flights["mujoco_quadruple"], flights["project"])
    fine = max_differences(flights["mujoco_double"], flights["project"])
    show(f"MuJoCo {4 * MUJOCO_DT * 1e3:g} ms vs project {PROJECT_DT * 1e3:g} ms", coarse)
    show(f"MuJoCo {2 * MUJOCO_DT * 1e3:g} ms vs project {PROJECT_DT * 1e3:g} ms", fine)
    for key in ("uav", "payload"):
        order = math.log2(coarse[key] / fine[key])
        print(f"observed order of MuJoCo's RK4, {key}: {order:.2f}")
        assert 3.5 < order < 4.5


def test_payload_inertia_bias_is_negligible(flights):
    # The payload's own inertia (absent from the point-mass model) moves the payload linearly in it:
    # 1e3 and 1e4 times PAYLOAD_INERTIA change it 1e3 and 1e4 times the bias it leaves at 1e-13.
    reference = flights["mujoco_double"]
    changes = [
        max_differences(mujoco_flight(2 * MUJOCO_DT, payload_inertia=scale * PAYLOAD_INERTIA), reference)["payload"]
        for scale in (1e3, 1e4)
    ]
    bias = changes[0] / 1e3
    print(
        f"\npayload inertia x1e3: payload moves {changes[0]:.2e} m, x1e4: {changes[1]:.2e} m; "
        f"bias at {PAYLOAD_INERTIA:g} kg m^2: {bias:.1e} m"
    )
    assert changes[1] / changes[0] == pytest.approx(10.0, rel=0.05)
    assert bias < 0.1 * POSITION_TOL


NEGATIVE_CONTROL = 1.0  # [s]: long enough to miss by far, short enough that reversed drag stays finite


@pytest.mark.parametrize(
    "label, options",
    [
        ("U2-U4 applied as body torques (no W^-T)", {"torque": "body"}),
        ("drag sign reversed", {"drag_sign": -1.0}),
    ],
)
def test_mujoco_detects_a_wrong_model(flights, label, options):
    # The test can fail: a MuJoCo system built with one of these mistakes misses by far.
    n = round(NEGATIVE_CONTROL / CTRL_DT) + 1
    diff = max_differences(mujoco_flight(MUJOCO_DT, NEGATIVE_CONTROL, **options), flights["project"][:n])
    show(f"negative control, {label}, {NEGATIVE_CONTROL:g} s", diff)
    assert np.all(np.isfinite(list(diff.values())))
    assert not within_tolerance(diff, scale=1e6)


def test_mujoco_detects_drag_held_over_each_step(flights):
    # Drag from xfrc_applied, set from the velocities at the start of each mj_step, is a first-order
    # approximation: it misses by more than the tolerance, which the per-stage callback does not.
    n = round(NEGATIVE_CONTROL / CTRL_DT) + 1
    diff = max_differences(mujoco_flight(MUJOCO_DT, NEGATIVE_CONTROL, drag_held=True), flights["project"][:n])
    show(f"negative control, drag held per {MUJOCO_DT * 1e3:g} ms step, {NEGATIVE_CONTROL:g} s", diff)
    assert not within_tolerance(diff, scale=1e6)
