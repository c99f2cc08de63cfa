"""Derive the equations of motion of the UAV with a rod-suspended payload from the Lagrangian.

This script is the single source of the model's equations. It builds the kinetic and potential
energy of Eqs. 3, 6, 7 and 9 of the paper, differentiates the Lagrangian (Eq. 10) with sympy,
derives the generalized forces from Eq. 11 (virtual work of the thrust and of the disturbance
forces), and writes plain-Python code for

    M(q)                  mass matrix (Eq. 13)
    h(q, qd) = C(q, qd) qd + G(q)   Coriolis/centrifugal plus gravity vector (Eq. 13)
    Q(q, u, d) = B(q) u + E(q) d    generalized forces (Eqs. 11-12)

into ``uav_payload_env/_generated_model.py``. It also compares the derived matrices with the
printed ones of Section 2.2 and reports every entry that disagrees (the paper's errata).

Usage:
    python tools/derive_model.py            # regenerate the module and print the errata
    python tools/derive_model.py --check    # exit 1 if the committed module is out of date
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / "uav_payload_env" / "_generated_model.py"

# Parameter order matches UAVParams.as_array().
m, Ixx, Iyy, Izz, g, mp, l, Cdv, Cdp = sp.symbols("m I_xx I_yy I_zz g m_p l C_d_v C_d_p", positive=True)
PARAMS = (m, Ixx, Iyy, Izz, g, mp, l, Cdv, Cdp)

x, y, z, phi, th, psi, al, be = sp.symbols("x y z phi theta psi alpha beta", real=True)
q = sp.Matrix([x, y, z, phi, th, psi, al, be])
qd = sp.Matrix(sp.symbols("xd yd zd phid thetad psid alphad betad", real=True))
U = sp.Matrix(sp.symbols("U1 U2 U3 U4", real=True))
D = sp.Matrix(sp.symbols("dvx dvy dvz dpx dpy dpz", real=True))
s, c = sp.sin, sp.cos


def rotation_matrix() -> sp.Matrix:
    """R = T_phi T_theta T_psi, inertial -> body (Eqs. 1-2)."""
    T_psi = sp.Matrix([[c(psi), s(psi), 0], [-s(psi), c(psi), 0], [0, 0, 1]])
    T_th = sp.Matrix([[c(th), 0, -s(th)], [0, 1, 0], [s(th), 0, c(th)]])
    T_phi = sp.Matrix([[1, 0, 0], [0, c(phi), s(phi)], [0, -s(phi), c(phi)]])
    return T_phi * T_th * T_psi


def positions() -> tuple[sp.Matrix, sp.Matrix]:
    r = sp.Matrix([x, y, z])
    r_p = sp.Matrix([x + l * c(al) * s(be), y - l * s(al), z + l * c(al) * c(be)])  # Eq. 3
    return r, r_p


def body_rates() -> sp.Matrix:
    """omega_B from Euler rates: the sum of Eq. 4, evaluated with the rotation matrices."""
    T_th = sp.Matrix([[c(th), 0, -s(th)], [0, 1, 0], [s(th), 0, c(th)]])
    T_phi = sp.Matrix([[1, 0, 0], [0, c(phi), s(phi)], [0, -s(phi), c(phi)]])
    return T_phi * T_th * sp.Matrix([0, 0, qd[5]]) + T_phi * sp.Matrix([0, qd[4], 0]) + sp.Matrix([qd[3], 0, 0])


def derive() -> dict[str, sp.Matrix]:
    r, r_p = positions()
    J_r = r.jacobian(q)
    J_p = r_p.jacobian(q)
    v = J_r * qd
    v_p = J_p * qd
    w = body_rates()
    J = sp.diag(Ixx, Iyy, Izz)
    T = (mp * v_p.dot(v_p) + m * v.dot(v) + (w.T * J * w)[0, 0]) / 2  # Eq. 7
    V = -m * g * z - mp * g * (z + l * c(al) * c(be))  # Eq. 9
    dT_dqd = sp.Matrix([sp.diff(T, qi) for qi in qd])
    M = dT_dqd.jacobian(qd).applyfunc(sp.simplify)
    # d/dt(dT/dqd) = M qdd + (d(dT/dqd)/dq) qd, so the bias is that second term - dT/dq + dV/dq.
    coriolis = dT_dqd.jacobian(q) * qd - sp.Matrix([sp.diff(T, qi) for qi in q])
    G = sp.Matrix([sp.diff(V, qi) for qi in q])
    h = (coriolis + G).applyfunc(sp.expand)
    thrust_dir = rotation_matrix()[2, :].T  # body k axis in the inertial frame (Eq. 2, third row)
    B = sp.zeros(8, 4)
    B[0:3, 0] = thrust_dir
    B[3, 1] = B[4, 2] = B[5, 3] = 1  # Eqs. 12d-f: U2..U4 act on the Euler-angle coordinates.
    E = sp.Matrix.hstack(J_r.T, J_p.T)  # Eq. 11: virtual work of d_v at r and of d_p at r_p.
    return {"M": M, "h": h, "G": G, "coriolis": coriolis, "B": B, "E": E, "T": T, "V": V}


def printed_matrices() -> dict[str, sp.Matrix]:
    """The matrices exactly as printed in Section 2.2 of the paper."""
    ad, bd = qd[6], qd[7]
    phid, thd, psid = qd[3], qd[4], qd[5]
    sa, ca, sb, cb = s(al), c(al), s(be), c(be)
    sph, cph, sth, cth = s(phi), c(phi), s(th), c(th)
    m55 = Iyy * cph**2 + Izz * sph**2
    m56 = sph * cph * cth * (Iyy - Izz)
    m66 = Ixx * sth**2 + cth**2 * (Iyy * sph**2 + Izz * cph**2)
    M = sp.Matrix(
        [
            [m + mp, 0, 0, 0, 0, 0, -mp * l * sa * sb, mp * l * ca * cb],
            [0, m + mp, 0, 0, 0, 0, -mp * l * ca, 0],
            [0, 0, m + mp, 0, 0, 0, -mp * l * sa * cb, -mp * l * ca * sb],
            [0, 0, 0, Ixx, 0, -Ixx * sth, 0, 0],
            [0, 0, 0, 0, m55, m56, 0, 0],
            [0, 0, 0, -Ixx * sth, m56, m66, 0, 0],
            [-mp * l * sa * sb, -mp * l * ca, -mp * l * sa * cb, 0, 0, 0, mp * l**2, 0],
            [mp * l * ca * cb, 0, -mp * l * sb * ca, 0, 0, 0, 0, mp * l**2 * ca**2],
        ]
    )
    c44 = 0
    c45 = sph * cph * (Iyy - Izz) * thd + sph**2 * cth * (Iyy - Izz) * psid
    c46 = sph * cph * cth**2 * (Izz - Iyy) * psid + cph**2 * cth * (Izz - Iyy) * thd - Ixx * cth * thd
    c54 = Izz * psid * cth + (Iyy - Ixx) * (-thd * sth * cph + psid * cth * cph**2 - psid * cth * sph**2)
    c55 = -(Iyy - Ixx) * sph * cph * phid
    c56 = psid * sth * cth * (-Izz + Iyy * sph**2 + Ixx * cph**2)
    c64 = -(Ixx * thd * cth - (Iyy - Ixx) * (psid * cth**2 * sph * cph))
    c65 = (
        Izz * psid * sth * cth
        - (Iyy - Ixx) * (thd * sth * cph * sph + phid * cth * sph**2)
        - (Iyy + Ixx) * (psid * sth * cth * cph**2 - phid * cth * cph**2)
    )
    c66 = Izz * thd * sth * cth - (Iyy + Ixx) * (thd * sth * cth * sph**2) + (Iyy - Ixx) * phid * cth**2 * sph * cph
    C = sp.zeros(8, 8)
    C[0, 6] = mp * l * (-ca * sb * ad - sa * cb * bd)
    C[0, 7] = mp * l * (-sa * cb * ad - sa * sb * bd)
    C[1, 6] = mp * l * sa * ad
    C[2, 6] = mp * l * (-ca * cb * ad + sa * sb * bd)
    C[2, 7] = mp * l * (sa * sb * ad - ca * cb * bd)
    C[3, 3:6] = sp.Matrix([[c44, c45, c46]])
    C[4, 3:6] = sp.Matrix([[c54, c55, c56]])
    C[5, 3:6] = sp.Matrix([[c64, c65, c66]])
    C[6, 7] = mp * l**2 * sa * ca * bd
    C[7, 6] = -mp * l**2 * sa * ca * bd
    C[7, 7] = -mp * l**2 * sa * ca * ad
    G = sp.Matrix([0, 0, -(m + mp) * g, 0, 0, 0, mp * g * l * sa * cb, mp * g * l * ca * sb])
    E = sp.zeros(8, 6)
    E[0:3, 0:3] = sp.eye(3)
    E[0:3, 3:6] = sp.eye(3)
    E[6, 3:6] = sp.Matrix([[-l * sa * sb, -l * ca, -l * sa * cb]])
    E[7, 3:6] = sp.Matrix([[l * ca * cb, 0, l * ca * sb]])
    return {"M": M, "C": C, "G": G, "E": E}


def errata(derived: dict[str, sp.Matrix]) -> list[str]:
    """Every place where the printed matrices disagree with the derivation."""
    printed = printed_matrices()
    lines = []
    for name in ("M", "G", "E"):
        diff = (printed[name] - derived[name]).applyfunc(sp.simplify)
        for i in range(diff.rows):
            for j in range(diff.cols):
                if diff[i, j] != 0:
                    lines.append(
                        f"{name}[{i + 1},{j + 1}]: printed {printed[name][i, j]}, derived {sp.simplify(derived[name][i, j])}"
                    )
        if not any(diff):
            lines.append(f"{name}: printed matrix equals the derivation")
    # C is not unique; only the product C qd is. Compare row by row.
    Cqd_printed = printed["C"] * qd
    for i in range(8):
        d = sp.simplify(sp.expand(sp.expand_trig(Cqd_printed[i] - derived["coriolis"][i])))
        if d != 0:
            lines.append(
                f"(C qd)[{i + 1}] ({['x', 'y', 'z', 'phi', 'theta', 'psi', 'alpha', 'beta'][i]} row): "
                f"printed minus derived = {sp.factor(d)}"
            )
        else:
            lines.append(f"(C qd)[{i + 1}]: printed row equals the derivation")
    return lines


def _emit(name: str, args: list[str], exprs: list[sp.Expr], doc: str) -> str:
    subs, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t"), optimizations="basic")
    body = [f"def {name}({', '.join(args)}, out):", f'    """{doc}"""']
    body.append("    " + ", ".join(str(s_) for s_ in q) + " = q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7]")
    if "qd" in args:
        body.append("    " + ", ".join(str(s_) for s_ in qd) + " = " + ", ".join(f"qd[{i}]" for i in range(8)))
    if "u" in args:
        body.append("    U1, U2, U3, U4 = u[0], u[1], u[2], u[3]")
    if "d" in args:
        body.append("    dvx, dvy, dvz, dpx, dpy, dpz = d[0], d[1], d[2], d[3], d[4], d[5]")
    body.append("    m, I_xx, I_yy, I_zz, g, m_p, l = p[0], p[1], p[2], p[3], p[4], p[5], p[6]")
    printer = PythonCodePrinter({"standard": "python3", "fully_qualified_modules": False})
    for sym, expr in subs:
        body.append(f"    {sym} = {printer.doprint(expr)}")
    for k, expr in enumerate(reduced):
        body.append(f"    out[{k}] = {printer.doprint(expr)}")
    body.append("    return out")
    return "\n".join(body) + "\n"


def generate(derived: dict[str, sp.Matrix]) -> str:
    M = derived["M"]
    header = (
        '"""Equations of motion generated by tools/derive_model.py from the Lagrangian. Do not edit.\n\n'
        "Regenerate with `python tools/derive_model.py`; the test suite checks it is up to date.\n"
        "All functions take q (8,), qd (8,), u (4,), d (6,), p = UAVParams.as_array() and write into out.\n"
        '"""\n\n'
        "# ruff: noqa\n"
        "from math import cos, sin\n\n\n"
    )
    flat_M = [M[i, j] for i in range(8) for j in range(8)]
    Q = derived["B"] * U + derived["E"] * D
    parts = [
        _emit(
            "mass_matrix_flat",
            ["q", "p"],
            flat_M,
            "Row-major entries of M(q) (Eq. 13), out shape (64,).",
        ),
        _emit(
            "bias_vector",
            ["q", "qd", "p"],
            list(derived["h"]),
            "h = C(q, qd) qd + G(q) (Eq. 13), out shape (8,).",
        ),
        _emit(
            "generalized_forces",
            ["q", "u", "d", "p"],
            list(Q),
            "Q = B(q) u + E(q) d (Eqs. 11-12), out shape (8,).",
        ),
    ]
    return header + "\n\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="fail if the generated module is out of date")
    parser.add_argument("--no-errata", action="store_true", help="skip the comparison with the printed matrices")
    args = parser.parse_args(argv)
    derived = derive()
    code = generate(derived)
    if args.check:
        current = TARGET.read_text() if TARGET.exists() else ""
        if current != code:
            print(f"{TARGET} is out of date: run python tools/derive_model.py", file=sys.stderr)
            return 1
        print("generated model is up to date")
        return 0
    TARGET.write_text(code)
    print(f"wrote {TARGET.relative_to(ROOT)}")
    if not args.no_errata:
        print("Comparison with the matrices printed in Section 2.2:")
        for line in errata(derived):
            print("  " + line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
