"""Residual action: a learned correction added to a baseline controller's command.

    u = sat(u_base(obs) + s * a),    a in [-1, 1]^4,    s = residual_scale * authority

with the authority the half-range of each input (23.75 N of collective thrust, 2 / 2 / 0.5 N m
of the generalized forces for the default `ActuatorLimits`) and `residual_scale` a fraction per
channel (default 0.1: +-2.4 N of thrust, +-0.2 N m of roll/pitch, +-0.05 N m of yaw). The sum,
not only the residual, is saturated at the actuator limits. With a = 0 the wrapped environment
reproduces the baseline's episode exactly.

The baseline is evaluated once per step on the environment's observation, right after it
arrives, so its disturbance estimate d_hat and its command can extend the agent's observation
(`include_d_hat`, `include_base_action`). The baseline's observer learns the input actually
applied (base plus residual) from the environment's `last_action` observation entry, so the
residual is not mistaken for a disturbance.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from baselines.policy import BaselinePolicy
from uav_payload_env.actuators import input_to_action

__all__ = ["D_HAT_SCALE", "ResidualWrapper", "augment_observation", "combine", "residual_authority"]

D_HAT_SCALE = 1.0  # N per observation unit for the d_hat block


def residual_authority(limits) -> np.ndarray:
    """Half-range of each input [N, N m, N m, N m]: the physical size of one action unit."""
    return 0.5 * (limits.upper - limits.lower)


def combine(u_base: np.ndarray, residual: np.ndarray, step_size: np.ndarray, limits) -> np.ndarray:
    """Environment action(s) for u = sat(u_base + s a): float32 in [-1, 1], shape (4,) or (n, 4).

    The residual is clipped to [-1, 1] first; the sum is saturated at the actuator limits.
    """
    a = np.clip(np.asarray(residual, dtype=np.float64), -1.0, 1.0)
    return input_to_action(limits.saturate(u_base + step_size * a), limits).astype(np.float32)


def augment_observation(obs, d_hat, u_base, limits, include_d_hat: bool, include_base_action: bool):
    """Append the baseline's d_hat (N / D_HAT_SCALE) and/or its command (as an action) to obs."""
    parts = [np.asarray(obs, dtype=np.float32)]
    if include_d_hat:
        parts.append(np.clip(np.asarray(d_hat) / D_HAT_SCALE, -100, 100).astype(np.float32))
    if include_base_action:
        parts.append(input_to_action(u_base, limits).astype(np.float32))
    return np.concatenate(parts, axis=-1) if len(parts) > 1 else parts[0]


class ResidualWrapper(gym.Wrapper):
    """Turn a baseline (``"dobc"``, ``"reference"`` or a `BaselinePolicy`) into a residual-learning env.

    Args:
        env: a UAVPayloadEnv (possibly wrapped: TimeLimit, TrackingMetrics, ...).
        base: the baseline controller.
        residual_scale: fraction of the authority per channel, scalar or (4,), in (0, 1].
        include_d_hat: append the baseline observer's d_hat (6 entries, N / D_HAT_SCALE).
        include_base_action: append the baseline's command as a normalized action (4 entries).
    """

    def __init__(
        self,
        env: gym.Env,
        base: str | BaselinePolicy = "dobc",
        residual_scale: float | np.ndarray = 0.1,
        include_d_hat: bool = False,
        include_base_action: bool = False,
    ) -> None:
        super().__init__(env)
        self.base = base if isinstance(base, BaselinePolicy) else BaselinePolicy(base, env)
        scale = np.broadcast_to(np.asarray(residual_scale, dtype=np.float64), (4,)).copy()
        if not np.all(np.isfinite(scale)) or np.any(scale <= 0) or np.any(scale > 1):
            raise ValueError(f"residual_scale must be in (0, 1] per channel, got {residual_scale!r}")
        self.residual_scale = scale
        self.limits = self.base.limits
        self.step_size = scale * residual_authority(self.limits)  # s in u = u_base + s a
        self.include_d_hat = bool(include_d_hat)
        self.include_base_action = bool(include_base_action)
        extra = 6 * self.include_d_hat + 4 * self.include_base_action
        low = np.concatenate([env.observation_space.low, np.full(extra, -100.0, np.float32)])
        high = np.concatenate([env.observation_space.high, np.full(extra, 100.0, np.float32)])
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._u_base = np.zeros(4)

    def _augment(self, obs: np.ndarray, episode_start: bool) -> np.ndarray:
        self._u_base = self.base.command(obs, episode_start=[episode_start])
        return augment_observation(
            obs,
            self.base.d_hat[0],
            self._u_base,
            self.limits,
            self.include_d_hat,
            self.include_base_action,
        )

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.base.reset(1)
        return self._augment(obs, True), info

    def command(self, action: np.ndarray) -> np.ndarray:
        """The environment action for the residual `action`: float32, in [-1, 1]^4."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,) or not np.all(np.isfinite(a)):
            raise ValueError(f"residual action must be 4 finite numbers, got {action!r}")
        return combine(self._u_base, a, self.step_size, self.limits)

    def step(self, action):
        env_action = self.command(action)
        obs, reward, terminated, truncated, info = self.env.step(env_action)
        info = dict(info)
        info["base_input"] = self._u_base.copy()
        return self._augment(obs, False), reward, terminated, truncated, info
