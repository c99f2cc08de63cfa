"""Wrappers: episode tracking metrics (Eqs. 33-35) written as flat `info` keys, and the agent's
view of the observation (`AgentView`)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from .metrics import EPISODE_METRIC_KEYS, EpisodeRecorder
from .observation import AGENT_VIEW_DEFAULT, OBS_BOUND, agent_view, agent_view_dim, check_agent_view

__all__ = ["EPISODE_METRIC_KEYS", "AgentView", "TrackingMetrics"]

_ONE_ROW = np.ones(1, dtype=bool)


class TrackingMetrics(gym.Wrapper):
    """Accumulate IAE, ISE, ITAE (Eqs. 33-35 on e = r_d - r, time from the episode start), RMSE,
    maximum error, maximum payload swing and control effort; write them once, as flat `info` keys,
    in the step that ends the episode (terminated or truncated).

    Keys (`EPISODE_METRIC_KEYS`): `iae` [m s], `ise` [m^2 s], `itae` [m s^2], `rmse` [m],
    `max_error` [m], `max_swing_deg` (max of |alpha|, |beta| [deg]), `control_effort` (integral
    of ||a - a_hover||^2 dt over the normalized actions [s]), `episode_time` [s], `failed` (1.0 if
    terminated, else 0.0), `iae_mission` [m s] (IAE over the whole mission, `metrics.mission_iae`:
    after a termination the error is held at the env's `max_position_error`, or where it has none
    at the error of the last step, for the rest of `mission_duration`; equal to `iae` for an
    episode that was not terminated), `is_success` (1.0 when the mission was flown to its end with
    a mean error iae_mission / duration of at most `metrics.SUCCESS_MEAN_ERROR` = 0.25 m; SB3's
    convention) and `termination_message` (str). The samples are the reset
    observation and every step, recorded by `metrics.EpisodeRecorder` (one row), the recorder of
    the vector env, so the values equal `uav_payload_env.metrics` on the recorded trajectory to
    round-off. Use with `stable_baselines3.common.monitor.Monitor(env, info_keywords=EPISODE_METRIC_KEYS)`.

    The wrapped environment must provide `info["time"]`, `info["state"]`, `info["reference"]`
    (as `UAVPayloadEnv` does), and for `iae_mission` a `mission_duration` attribute [s] (without
    one, `iae_mission` equals `iae`).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._recorder = EpisodeRecorder(1)
        self.hover_action = np.asarray(self.env.unwrapped.hover_action, dtype=np.float64)

    @staticmethod
    def _sample(info: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(time [s], ||r_d - r|| [m], max(|alpha|, |beta|) [rad]) of one info, each shape (1,)."""
        state = info["state"]
        error = float(np.linalg.norm(info["reference"][0] - state[:3]))
        swing = float(np.max(np.abs(state[6:8])))
        return np.array([float(info["time"])]), np.array([error]), np.array([swing])

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._recorder.start(_ONE_ROW, *self._sample(info))
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        t, error, swing = self._sample(info)
        applied = self.env.unwrapped.last_action
        dt = float(t[0]) - float(self._recorder.last_t[0])
        effort = np.array([float(np.sum((applied - self.hover_action) ** 2)) * dt])
        self._recorder.add(_ONE_ROW, t, error, swing, effort)
        if terminated or truncated:
            unwrapped = self.env.unwrapped
            duration = getattr(unwrapped, "mission_duration", None)
            held = getattr(unwrapped, "max_position_error", None)
            if held is None:
                held = float(error[0])
            # Without a mission duration nothing is left to hold the error over: iae_mission = iae.
            result = self._recorder.episode(np.array([terminated]), 0.0 if duration is None else duration, held)
            info = dict(info)
            info.update({key: float(result[key][0]) for key in EPISODE_METRIC_KEYS})
            info["termination_message"] = str(info.get("termination_reason", ""))
        return obs, reward, terminated, truncated, info


class AgentView(gym.Wrapper):
    """The observation a policy without a controller learns from (`observation.agent_view`): the
    environment's observation less the absolute position, with the rotation matrix, body rates
    or body-frame velocity appended, then the `history` actions before the last one (which the
    observation holds), most recent first, the hover action before the episode's first steps. The native vector env's SB3 adapter offers
    the same view (`agents.mixture.AgentViewVecEnv`), entry for entry.

    Args:
        env: a `UAVPayloadEnv` (or a wrapper of one).
        extras: names of `observation.AGENT_VIEW_EXTRAS`.
        history: earlier actions in the view, 0-32 (the observation holds the last one already).
    """

    def __init__(self, env: gym.Env, extras=AGENT_VIEW_DEFAULT, history: int = 0) -> None:
        super().__init__(env)
        self.extras = check_agent_view(extras)
        if isinstance(history, bool) or not isinstance(history, (int, np.integer)) or not 0 <= history <= 32:
            raise ValueError(f"history must be an integer in [0, 32], got {history!r}")
        self.history = int(history)
        dim = agent_view_dim(self.extras, self.history)
        self.observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, (dim,), np.float32)
        self._hover = np.asarray(self.env.unwrapped.hover_action, dtype=np.float32)
        self._actions = np.tile(self._hover, self.history + 1)  # the last one first, then the history

    def _view(self, obs):
        return agent_view(obs, self.extras, self._actions[4:] if self.history else None)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._actions = np.tile(self._hover, self.history + 1)
        return self._view(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.history:
            clipped = np.clip(np.asarray(action, dtype=np.float32).reshape(4), -1.0, 1.0)
            self._actions = np.concatenate([clipped, self._actions[:-4]])
        return self._view(obs), reward, terminated, truncated, info
