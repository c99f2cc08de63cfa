"""The observation vector, defined once: layout, scaling, and its inverse for the baselines.

Each entry is the physical quantity divided by its scale (so typical values are of order one) and
stored as float32. `observation_to_state` recovers the state, the reference and the last applied
action, so the observer-based baselines can act from the observation alone.

| index | name | quantity | unit | scale |
|---|---|---|---|---|
| 0-2 | pos_error | e = r_d - r (inertial, k down) | m | 1 |
| 3-5 | vel_error | e_dot = r_d_dot - r_dot | m/s | 1 |
| 6-8 | attitude | phi, theta, psi | rad | 1 |
| 9-11 | attitude_rates | phi_dot, theta_dot, psi_dot (Euler rates) | rad/s | 5 |
| 12-13 | swing | alpha, beta (Eq. 3) | rad | 1 |
| 14-15 | swing_rates | alpha_dot, beta_dot | rad/s | 2 |
| 16-18 | ref_acc | r_d_ddot | m/s^2 | 2 |
| 19-21 | position | r | m | 10 |
| 22-24 | velocity | r_dot | m/s | 2 |
| 25-28 | last_action | action applied in the previous step (hover at reset) | 1 | 1 |
| 29-34 | ref_preview | r_d(t + 0.5 s) - r and r_d(t + 1 s) - r (the mission ahead) | m | 1 |
| 35 | progress | t / mission duration | 1 | 1 |

The preview and the progress let a value function (and a policy) know what the mission will ask
next; the baselines do not use them.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "AGENT_VIEW_DEFAULT",
    "AGENT_VIEW_EXTRAS",
    "OBS_BOUND",
    "OBS_DIM",
    "OBS_FIELDS",
    "OBS_SCALE",
    "PREVIEW_TIMES",
    "agent_view",
    "agent_view_dim",
    "build_observation",
    "check_agent_view",
    "fill_preview",
    "observation_to_state",
]

# Every scaled entry is clipped to +-OBS_BOUND (and NaN never enters: the env keeps finite states).
OBS_BOUND = 100.0

# name -> (start, stop, scale)
OBS_FIELDS: dict[str, tuple[int, int, float]] = {
    "pos_error": (0, 3, 1.0),
    "vel_error": (3, 6, 1.0),
    "attitude": (6, 9, 1.0),
    "attitude_rates": (9, 12, 5.0),
    "swing": (12, 14, 1.0),
    "swing_rates": (14, 16, 2.0),
    "ref_acc": (16, 19, 2.0),
    "position": (19, 22, 10.0),
    "velocity": (22, 25, 2.0),
    "last_action": (25, 29, 1.0),
    "ref_preview": (29, 35, 1.0),
    "progress": (35, 36, 1.0),
}
OBS_DIM = 36
PREVIEW_TIMES = (0.5, 1.0)  # [s] ahead of t
OBS_SCALE = np.ones(OBS_DIM)
for _start, _stop, _scale in OBS_FIELDS.values():
    OBS_SCALE[_start:_stop] = _scale
OBS_SCALE.setflags(write=False)


def fill_preview(obs: np.ndarray, position: np.ndarray, preview: np.ndarray, progress) -> None:
    """Write the preview entries (29-35) into float32 obs (..., 36) in place.

    Args:
        position: r (..., 3) [m]; preview: r_d at the PREVIEW_TIMES ahead (..., 2, 3) [m];
        progress: t / duration (...,).
    """
    rel = np.asarray(preview, dtype=np.float64) - np.asarray(position, dtype=np.float64)[..., None, :]
    obs[..., 29:35] = np.clip(rel, -OBS_BOUND, OBS_BOUND).reshape(rel.shape[:-2] + (6,))
    obs[..., 35] = np.clip(np.asarray(progress, dtype=np.float64), 0.0, OBS_BOUND)


def build_observation(
    state: np.ndarray,
    reference: np.ndarray,
    last_action: np.ndarray,
    preview: np.ndarray | None = None,
    progress=None,
    out=None,
) -> np.ndarray:
    """Observation for one environment (state (16,), reference (3, 3), last_action (4,), preview
    (2, 3), progress ()) or a batch (leading axis n); returns float32 (..., 36). Without a
    preview its entries are zero."""
    state = np.asarray(state, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    raw = np.empty(state.shape[:-1] + (OBS_DIM,))
    raw[..., 0:3] = reference[..., 0, :] - state[..., 0:3]
    raw[..., 3:6] = reference[..., 1, :] - state[..., 8:11]
    raw[..., 6:9] = state[..., 3:6]
    raw[..., 9:12] = state[..., 11:14]
    raw[..., 12:14] = state[..., 6:8]
    raw[..., 14:16] = state[..., 14:16]
    raw[..., 16:19] = reference[..., 2, :]
    raw[..., 19:22] = state[..., 0:3]
    raw[..., 22:25] = state[..., 8:11]
    raw[..., 25:29] = last_action
    raw[..., 29:] = 0.0
    raw /= OBS_SCALE
    np.clip(raw, -OBS_BOUND, OBS_BOUND, out=raw)
    obs = raw.astype(np.float32) if out is None else out
    if out is not None:
        out[...] = raw
    if preview is not None:
        fill_preview(obs, state[..., 0:3], preview, progress)
    return obs


def observation_to_state(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of `build_observation` up to float32 rounding: (state, reference, last_action).

    Shapes (..., 16), (..., 3, 3), (..., 4) for obs (..., 36).
    """
    obs = np.asarray(obs, dtype=np.float64)
    if obs.shape[-1] != OBS_DIM:
        raise ValueError(f"observation must have {OBS_DIM} entries in its last axis, got shape {obs.shape}")
    raw = obs * OBS_SCALE
    state = np.empty(raw.shape[:-1] + (16,))
    state[..., 0:3] = raw[..., 19:22]
    state[..., 3:6] = raw[..., 6:9]
    state[..., 6:8] = raw[..., 12:14]
    state[..., 8:11] = raw[..., 22:25]
    state[..., 11:14] = raw[..., 9:12]
    state[..., 14:16] = raw[..., 14:16]
    reference = np.empty(raw.shape[:-1] + (3, 3))
    reference[..., 0, :] = raw[..., 0:3] + state[..., 0:3]
    reference[..., 1, :] = raw[..., 3:6] + state[..., 8:11]
    reference[..., 2, :] = raw[..., 16:19]
    return state, reference, raw[..., 25:29].copy()


# The agent's view (`agent_view`): the observation without the absolute position, which no task
# needs and which ties a policy to where it was trained (a policy that saw only hover positions
# fails the paper mission's 8 m flight), with optional entries appended.
AGENT_VIEW_EXTRAS: dict[str, int] = {"rotation": 9, "body_rates": 3, "body_velocity": 3}
AGENT_VIEW_DEFAULT = ("rotation", "body_rates")
_KEPT = np.r_[0:19, 22:OBS_DIM]  # every entry but the position (19-21)


def agent_view_dim(extras=AGENT_VIEW_DEFAULT, history: int = 0) -> int:
    """Entries of `agent_view`'s output: 33 + the extras' + 4 per action of history."""
    return len(_KEPT) + sum(AGENT_VIEW_EXTRAS[name] for name in check_agent_view(extras)) + 4 * int(history)


def check_agent_view(extras) -> tuple[str, ...]:
    """The extras as a tuple in `AGENT_VIEW_EXTRAS` order, or ValueError naming an unknown one."""
    names = (extras,) if isinstance(extras, str) else tuple(extras)
    unknown = [name for name in names if name not in AGENT_VIEW_EXTRAS]
    if unknown:
        raise ValueError(f"unknown agent-view extras {unknown}; available: {list(AGENT_VIEW_EXTRAS)}")
    return tuple(name for name in AGENT_VIEW_EXTRAS if name in names)


def agent_view(obs: np.ndarray, extras=AGENT_VIEW_DEFAULT, history: np.ndarray | None = None) -> np.ndarray:
    """What a policy without a controller sees: `obs` (..., 36) less the absolute position, then
    the extras, then the action history.

    Extras, computed from the observation's attitude, rates and velocity:
    - `rotation`: R = T_phi T_theta T_psi (inertial to body, Eq. 2), row-major, 9 entries; its
      third column is gravity's direction in the body frame;
    - `body_rates`: omega = W(phi, theta) (phi_dot, theta_dot, psi_dot) [rad/s] / 5 (the Euler
      rates' scale);
    - `body_velocity`: R r_dot [m/s] / 2 (the velocity's scale).

    Args:
        obs: observations, shape (..., 36).
        extras: names of `AGENT_VIEW_EXTRAS`.
        history: the earlier actions, (..., 4 k) (most recent first), or None.

    Returns:
        float32 array (..., `agent_view_dim(extras, k)`).
    """
    obs = np.asarray(obs)
    names = check_agent_view(extras)
    parts = [obs[..., _KEPT].astype(np.float32)]
    raw = obs.astype(np.float64) * OBS_SCALE
    phi, theta, psi = raw[..., 6], raw[..., 7], raw[..., 8]
    sf, cf, st, ct, sp, cp = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta), np.sin(psi), np.cos(psi)
    rotation = np.stack(
        [ct * cp, sp * ct, -st, sf * st * cp - sp * cf, sf * st * sp + cf * cp, sf * ct,
         cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct], axis=-1,
    )  # fmt: skip
    if "rotation" in names:
        parts.append(rotation.astype(np.float32))
    if "body_rates" in names:
        phid, thetad, psid = raw[..., 9], raw[..., 10], raw[..., 11]
        omega = np.stack([phid - st * psid, cf * thetad + sf * ct * psid, -sf * thetad + cf * ct * psid], axis=-1)
        parts.append((omega / OBS_FIELDS["attitude_rates"][2]).astype(np.float32))
    if "body_velocity" in names:
        velocity = raw[..., 22:25]
        body = np.einsum("...ij,...j->...i", rotation.reshape(rotation.shape[:-1] + (3, 3)), velocity)
        parts.append((body / OBS_FIELDS["velocity"][2]).astype(np.float32))
    if history is not None:
        parts.append(np.asarray(history, dtype=np.float32))
    return np.clip(np.concatenate(parts, axis=-1), -OBS_BOUND, OBS_BOUND)
