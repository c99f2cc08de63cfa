"""Bounds of the residual's settings, shared by `agents.residual` (which enforces them), the
run-record loader (`agents.policies`) and train.py's argument checks. No imports: train.py checks
its arguments before numba, torch or gymnasium are loaded (`baselines.cli.StopControl`)."""

MAX_ACTION_REPEAT = 100  # train.py --action-repeat bound
MAX_SETPOINT_SCALE = 10.0  # [m, m/s] per action unit
MAX_ACCEL_SCALE = 20.0  # [m/s^2] per action unit
