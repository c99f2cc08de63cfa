"""Wrappers: episode tracking metrics (Eqs. 33-35) written as flat `info` keys."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from .metrics import MetricAccumulator, mission_iae

__all__ = ["EPISODE_METRIC_KEYS", "TrackingMetrics"]

EPISODE_METRIC_KEYS = (
    "iae",
    "ise",
    "itae",
    "rmse",
    "max_error",
    "max_swing_deg",
    "control_effort",
    "episode_time",
    "failed",
    "iae_mission",
)


class TrackingMetrics(gym.Wrapper):
    """Accumulate IAE, ISE, ITAE (Eqs. 33-35 on e = r_d - r, time from the episode start), RMSE,
    maximum error, maximum payload swing and control effort; write them once, as flat `info` keys,
    in the step that ends the episode (terminated or truncated).

    Keys: `iae` [m s], `ise` [m^2 s], `itae` [m s^2], `rmse` [m], `max_error` [m], `max_swing_deg`
    (max of |alpha|, |beta| [deg]), `control_effort` (integral of ||a - a_hover||^2 dt over the
    normalized actions [s]), `episode_time` [s], `failed` (1.0 if terminated, else 0.0),
    `iae_mission` [m s] (IAE over the whole mission, `metrics.mission_iae`: after a termination
    the error is held at the env's `max_position_error`, or where it has none at the error of the
    last step, for the rest of `mission_duration`; equal to `iae` for an episode that was not
    terminated) and `termination_message` (str). The samples are the reset observation and every step, integrated
    with the trapezoid rule, so the values equal `uav_payload_env.metrics` on the recorded
    trajectory. Use with `stable_baselines3.common.monitor.Monitor(env, info_keywords=EPISODE_METRIC_KEYS)`.

    The wrapped environment must provide `info["time"]`, `info["state"]`, `info["reference"]`
    (as `UAVPayloadEnv` does), and for `iae_mission` a `mission_duration` attribute [s] (without
    one, `iae_mission` equals `iae`).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._acc = MetricAccumulator()
        self._max_swing = 0.0
        self._effort = 0.0
        self._last_t = 0.0
        self._t0 = 0.0
        self.hover_action = np.asarray(self.env.unwrapped.hover_action, dtype=np.float64)

    def _record(self, info: dict) -> None:
        state = info["state"]
        self._acc.update(float(info["time"]), info["reference"][0] - state[:3])
        self._max_swing = max(self._max_swing, float(np.max(np.abs(state[6:8]))))

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._acc.reset()
        self._max_swing = 0.0
        self._effort = 0.0
        self._last_t = float(info["time"])
        self._t0 = self._last_t
        self._record(info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        t = float(info["time"])
        applied = self.env.unwrapped.last_action
        self._effort += float(np.sum((applied - self.hover_action) ** 2)) * (t - self._last_t)
        self._last_t = t
        self._record(info)
        if terminated or truncated:
            result = (
                self._acc.result()
                if self._acc.n_samples >= 2
                else dict.fromkeys(("iae", "ise", "itae", "rmse", "max_error"), 0.0)
            )
            info = dict(info)
            info.update({k: float(v) for k, v in result.items()})
            info["max_swing_deg"] = math.degrees(self._max_swing)
            info["control_effort"] = self._effort
            info["episode_time"] = t
            info["failed"] = float(terminated)
            unwrapped = self.env.unwrapped
            duration = getattr(unwrapped, "mission_duration", None)
            if terminated and duration is not None:
                held = getattr(unwrapped, "max_position_error", None)
                if held is None:
                    held = float(np.linalg.norm(info["reference"][0] - info["state"][:3]))
                info["iae_mission"] = mission_iae(info["iae"], t - self._t0, duration, held)
            else:
                info["iae_mission"] = info["iae"]
            info["termination_message"] = str(info.get("termination_reason", ""))
        return obs, reward, terminated, truncated, info
