"""Layout of the 16-element state vector x = (q, q_dot), defined once (Eq. 14).

q = (x, y, z, phi, theta, psi, alpha, beta): UAV position in the inertial frame (k down) [m],
Euler angles roll, pitch, yaw (Eq. 1) [rad], payload swing angles (Eq. 3) [rad].
"""

from __future__ import annotations

N_Q = 8
N_STATE = 16
N_INPUT = 4
N_DIST = 6

Q = slice(0, 8)
QD = slice(8, 16)
POS = slice(0, 3)
ATT = slice(3, 6)
SWING = slice(6, 8)
VEL = slice(8, 11)
ATT_RATES = slice(11, 14)
SWING_RATES = slice(14, 16)

# Coordinate indices into q.
X, Y, Z, PHI, THETA, PSI, ALPHA, BETA = range(8)
