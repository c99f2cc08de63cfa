"""Step responses of the Reference controller in still air (the gain figures of docs/paper_notes.md).

python tools/step_response.py
"""

from __future__ import annotations

import numpy as np

from baselines.controllers import ReferenceController
from uav_payload_env.simulation import simulate
from uav_payload_env.trajectories import Hover
from uav_payload_env.wind.models import ConstantWind


def main() -> None:
    for axis, target in ((2, -0.5), (0, 1.0)):
        goal = [0.0, 0.0, 0.0]
        goal[axis] = target
        r = simulate(
            ReferenceController(),
            Hover(tuple(goal), duration=12.0),
            ConstantWind((0, 0, 0)),
            x0=np.zeros(16),
        )
        y = r.x[:, axis] / target
        rise = r.t[np.argmax(y >= 0.9)] - r.t[np.argmax(y >= 0.1)]
        settle = r.t[np.flatnonzero(np.abs(y - 1) > 0.02)[-1]]
        print(
            f"{'xyz'[axis]} step {target:+.1f} m: rise (10-90%) {rise:.2f} s, overshoot {100 * (y.max() - 1):.1f} %, "
            f"2% settling {settle:.2f} s, max tilt {np.degrees(np.abs(r.x[:, 3:5]).max()):.1f} deg, "
            f"max swing {np.degrees(np.abs(r.x[:, 6:8]).max()):.1f} deg, thrust {-r.u[:, 0].max():.1f}-{-r.u[:, 0].min():.1f} N, "
            f"max |torque| {np.abs(r.u[:, 1:]).max():.2f} N m"
        )


if __name__ == "__main__":
    main()
