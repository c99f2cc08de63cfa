"""Bounds on what the package accepts, defined once, so every output stays finite and every
episode fits in memory and time (issues 10.7, 10.8; docs/robustness.md).

Each bound is far beyond any multirotor mission, so no realistic input meets it, and tight enough
that float64 arithmetic on the accepted inputs cannot overflow: with every state entry within
``STATE_BOUND``, a rod of at most ``MAX_ROD_LENGTH``, drag coefficients of at most
``MAX_DRAG_COEFFICIENT`` and winds of at most ``MAX_WIND_SPEED``, the drag force stays below
1e19 N, and a position error below 4e6 m keeps ISE below 1e13 m^2 s per second of episode.

| name | value | bounds |
|---|---|---|
| ``STATE_BOUND`` | 1e6 | every state entry [m, rad, m/s, rad/s]: initial states, and the RK5 substeps (a substep past it ends the episode as a numerical failure, like a non-finite one) |
| ``REFERENCE_BOUND`` | 1e6 m | reference positions (waypoints, centres, radii, amplitudes, altitudes, and every sample the environment evaluates) |
| ``MAX_WIND_SPEED`` | 150 m/s | a constant wind's speed, a random constant wind's or gust's speed range, a Dryden model's mean wind and intensities (the strongest gust measured near the ground, 113 m/s, is below it) |
| ``MAX_DRAG_COEFFICIENT`` | 100 kg/m | ``UAVParams.C_d_v``, ``C_d_p`` (0.5 rho C_D A for a 100 m^2 flat plate is 74 kg/m) |
| ``MAX_ROD_LENGTH`` | 100 m | ``UAVParams.l`` |
| ``MAX_MISSION_DURATION`` | 86,400 s | a trajectory's duration (one day; multirotor endurance is under an hour) |
| ``MAX_MISSION_STEPS`` | 1,000,000 | mission duration / ctrl_dt (the reference is precomputed on the control grid, 72 bytes a step: 72 MB at the bound) |
| ``MAX_SUBSTEPS`` | 10,000 | ctrl_dt / sim_dt (a wind sample per substep and environment) |
| ``MAX_GUSTS`` | 1,000 | ``DiscreteGust.n_gusts`` (drawn one by one at every reset: about 6 ms at the bound) |
"""

from __future__ import annotations

__all__ = [
    "MAX_DRAG_COEFFICIENT",
    "MAX_GUSTS",
    "MAX_MISSION_DURATION",
    "MAX_MISSION_STEPS",
    "MAX_ROD_LENGTH",
    "MAX_SUBSTEPS",
    "MAX_WIND_SPEED",
    "REFERENCE_BOUND",
    "STATE_BOUND",
]

STATE_BOUND = 1e6
REFERENCE_BOUND = 1e6  # [m]
MAX_WIND_SPEED = 150.0  # [m/s]
MAX_DRAG_COEFFICIENT = 100.0  # [kg/m]
MAX_ROD_LENGTH = 100.0  # [m]
MAX_MISSION_DURATION = 86_400.0  # [s]
MAX_MISSION_STEPS = 1_000_000
MAX_SUBSTEPS = 10_000
MAX_GUSTS = 1_000
