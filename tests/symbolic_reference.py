"""An independent derivation of the equations of motion with sympy.physics.mechanics.

tools/derive_model.py differentiates hand-written energy expressions (Eqs. 3, 6, 7, 9). This
module builds the same system from reference frames, points and bodies instead: the payload
position, the body angular velocity and the virtual work of the forces are computed by sympy's
vector kinematics, so none of Eqs. 3-6, 11 or 12 enters. U2..U4 are, as in the paper (Eqs.
12d-f), generalized forces on the Euler-angle coordinates and are added to their rows.
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp
from sympy.physics import mechanics as me


@functools.lru_cache(maxsize=1)
def lagrange_model():
    """Return f(q, qd, u, d, p) -> (M (8, 8), forcing (8,)) with M qdd = forcing."""
    q = me.dynamicsymbols("x y z phi theta psi alpha beta")
    qd = [me.dynamicsymbols(f"{s}", 1) for s in ("x", "y", "z", "phi", "theta", "psi", "alpha", "beta")]
    x, y, z, phi, theta, psi, alpha, beta = q
    m, Ixx, Iyy, Izz, g, mp, l = sp.symbols("m I_xx I_yy I_zz g m_p l", positive=True)
    U1, U2, U3, U4 = sp.symbols("U1:5")
    dv = sp.symbols("dvx dvy dvz")
    dp = sp.symbols("dpx dpy dpz")

    N = me.ReferenceFrame("N")  # inertial, N.z points down
    B = me.ReferenceFrame("B")
    B.orient_body_fixed(N, (psi, theta, phi), "ZYX")  # yaw, then pitch, then roll (Eq. 1)
    A1 = me.ReferenceFrame("A1")
    A1.orient_axis(N, N.y, beta)  # first payload rotation about j (Section 2.1.1)
    A2 = me.ReferenceFrame("A2")
    A2.orient_axis(A1, A1.x, alpha)  # then about i_1

    O = me.Point("O")
    O.set_vel(N, 0)
    P = O.locatenew("P", x * N.x + y * N.y + z * N.z)
    P.set_vel(N, P.pos_from(O).dt(N))
    Pp = P.locatenew("Pp", l * A2.z)
    Pp.set_vel(N, Pp.pos_from(O).dt(N))

    uav = me.RigidBody("uav", P, B, m, (me.inertia(B, Ixx, Iyy, Izz), P))
    payload = me.Particle("payload", Pp, mp)
    uav.potential_energy = -m * g * z  # height is -z
    payload.potential_energy = -mp * g * Pp.pos_from(O).dot(N.z)
    Lag = me.Lagrangian(N, uav, payload)
    forces = [
        (P, U1 * B.z + dv[0] * N.x + dv[1] * N.y + dv[2] * N.z),
        (Pp, dp[0] * N.x + dp[1] * N.y + dp[2] * N.z),
    ]
    lm = me.LagrangesMethod(Lag, q, forcelist=forces, frame=N)
    lm.form_lagranges_equations()
    forcing = lm.forcing + sp.Matrix([0, 0, 0, U2, U3, U4, 0, 0])

    qs = sp.symbols("q0:8")
    qds = sp.symbols("qd0:8")
    subs = dict(zip(qd, qds, strict=True)) | dict(zip(q, qs, strict=True))
    M_expr = lm.mass_matrix.subs(subs)
    F_expr = forcing.subs(subs)
    args = (qs, qds, (U1, U2, U3, U4), dv + dp, (m, Ixx, Iyy, Izz, g, mp, l))
    M_fun = sp.lambdify(args, M_expr, "numpy")
    F_fun = sp.lambdify(args, F_expr, "numpy")

    def evaluate(qv, qdv, uv, dvec, pv):
        a = (tuple(qv), tuple(qdv), tuple(uv), tuple(dvec), tuple(pv))
        return np.array(M_fun(*a), dtype=float), np.array(F_fun(*a), dtype=float).ravel()

    return evaluate
