"""Residual actions: a learned correction on top of a baseline controller, at three levels.

`RESIDUALS` names the interfaces (``train.py --residual``; `ResidualInterface` says where each
enters the baseline), `ResidualWrapper` makes a residual-learning env of one environment, and
`ObservationExtras` appends the baseline's values to the agent's observation (the vector adapter
is `agents.vec_env.SB3VectorEnv`). With a = 0 every interface reproduces the baseline's episode
bit for bit (tests/test_residual.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numba
import numpy as np

from agents.limits import MAX_ACCEL_SCALE, MAX_ACTION_REPEAT, MAX_SETPOINT_SCALE
from baselines.policy import BaselinePolicy
from uav_payload_env.actuators import input_to_action

__all__ = [
    "D_HAT_RATE_SCALE",
    "D_HAT_SCALE",
    "RESIDUALS",
    "ResidualInterface",
    "ResidualWrapper",
    "augment_observation",
    "combine",
    "extra_size",
    "residual_authority",
]

D_HAT_SCALE = 1.0  # N per observation unit for the d_hat block
D_HAT_RATE_SCALE = 10.0  # N/s per observation unit for the d_hat rate block (its change over 0.1 s)
RESIDUALS = {"torque": 4, "setpoint": 6, "accel": 3}  # interface -> action entries


def residual_authority(limits) -> np.ndarray:
    """Half-range of each input [N, N m, N m, N m]: the physical size of one action unit."""
    return 0.5 * (limits.upper - limits.lower)


def combine(u_base: np.ndarray, residual: np.ndarray, step_size: np.ndarray, limits) -> np.ndarray:
    """Environment action(s) for u = sat(u_base + s a): float32 in [-1, 1], shape (4,) or (n, 4).

    The residual is clipped to [-1, 1] first; the sum is saturated at the actuator limits.
    """
    a = np.clip(np.asarray(residual, dtype=np.float64), -1.0, 1.0)
    return input_to_action(limits.saturate(u_base + step_size * a), limits).astype(np.float32)


def _positive(name: str, value, shape: int, upper: float | None = None) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (shape,)).copy()
    bad = ~np.isfinite(arr) | (arr <= 0) | ((arr > upper) if upper is not None else False)
    if np.any(bad):
        bound = f"(0, {upper:g}]" if upper is not None else "> 0 and finite"
        raise ValueError(f"{name} must be in {bound} per channel, got {value!r}")
    return arr


@dataclass(frozen=True)
class ResidualInterface:
    """Where the residual enters the baseline, and the size of one action unit.

    - ``"torque"`` (the input level, 4 action entries): u = sat(u_base(obs) + s a), s =
      `residual_scale` x the half-range of each input (default 0.1: +-2.4 N of thrust, +-0.2 N m
      of roll/pitch, +-0.05 N m of yaw). The sum, not only the residual, is saturated.
    - ``"setpoint"`` (the outer loop, 6 entries): the baseline tracks the reference position
      shifted by `setpoint_scale` a[0:3] [m] and the reference velocity shifted by
      `setpoint_scale` a[3:6] [m/s]; its own law (with its observer's current estimate) turns that
      into u.
    - ``"accel"`` (the outer loop's feedforward, 3 entries): the reference acceleration the
      baseline's exact linearization tracks is shifted by `accel_scale` a [m/s^2], a force of m a
      on the UAV that the law places with the attitude and thrust it would use for a disturbance.

    a is clipped to [-1, 1]. The outer-loop residuals need the baseline's command to depend on the
    action, so the baseline is split in two (`baselines.policy.BaselinePolicy.observe` / `act`):
    its observer is advanced when the observation arrives (so an estimate appended to the
    observation is the current step's), its command is computed when the action arrives.

    Build it with `ResidualInterface.make`; `scale` is in the physical units of the channel:
    N and N m (torque), m and m/s (setpoint), m/s^2 (accel).
    """

    kind: str
    scale: np.ndarray

    @classmethod
    def make(cls, kind: str = "torque", limits=None, residual_scale=0.1, setpoint_scale=0.1, accel_scale=1.0):
        if kind not in RESIDUALS:
            raise ValueError(f"unknown residual interface {kind!r}; available: {sorted(RESIDUALS)}")
        if kind == "torque":
            if limits is None:
                raise ValueError("the torque residual needs the actuator limits")
            scale = _positive("residual_scale", residual_scale, 4, 1.0) * residual_authority(limits)
        elif kind == "setpoint":
            scale = np.repeat(_positive("setpoint_scale", setpoint_scale, 2, MAX_SETPOINT_SCALE), 3)
        else:
            scale = _positive("accel_scale", accel_scale, 3, MAX_ACCEL_SCALE)
        return cls(kind, scale)

    @property
    def action_dim(self) -> int:
        return RESIDUALS[self.kind]

    def command(self, base: BaselinePolicy, actions: np.ndarray, limits) -> tuple[np.ndarray, np.ndarray]:
        """Environment actions (n, 4) float32 for residual `actions` (n, action_dim), after
        `base.observe` of the current observations, and the baseline's own command (n, 4) [N, N m]
        (before the torque residual; for the outer-loop residuals, for the shifted references)."""
        a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        if self.kind == "torque":
            u_base = base.act()
            return combine(u_base, a, self.scale, limits), u_base
        references = base.references.copy()
        if self.kind == "setpoint":
            references[:, 0] += self.scale[:3] * a[:, :3]
            references[:, 1] += self.scale[3:] * a[:, 3:]
        else:
            references[:, 2] += self.scale * a
        u_base, env_actions = base.act_both(references)
        return env_actions, u_base


def extra_size(include_d_hat: bool, include_base_action: bool, include_d_hat_rate: bool = False) -> int:
    return 6 * bool(include_d_hat) + 4 * bool(include_base_action) + 6 * bool(include_d_hat_rate)


def augment_observation(obs, d_hat, u_base, limits, include_d_hat: bool, include_base_action: bool, d_hat_rate=None):
    """Append the baseline's d_hat (N / D_HAT_SCALE), its command (as an action) and/or the rate
    of d_hat (N/s / D_HAT_RATE_SCALE, when `d_hat_rate` is given) to obs."""
    parts = [np.asarray(obs, dtype=np.float32)]
    if include_d_hat:
        parts.append(np.clip(np.asarray(d_hat) / D_HAT_SCALE, -100, 100).astype(np.float32))
    if include_base_action:
        parts.append(input_to_action(u_base, limits).astype(np.float32))
    if d_hat_rate is not None:
        parts.append(np.clip(np.asarray(d_hat_rate) / D_HAT_RATE_SCALE, -100, 100).astype(np.float32))
    return np.concatenate(parts, axis=-1) if len(parts) > 1 else parts[0]


@numba.njit(cache=True, nogil=True, inline="always")
def _clip100(x):
    """np.clip(x, -100, 100) for a float (NaN stays NaN)."""
    if x != x:
        return x
    return min(max(x, -100.0), 100.0)


@numba.njit(cache=True, nogil=True)
def _extras_into(obs, d_hat, previous, starts, ctrl_dt, include_d_hat, include_rate, out):
    """`augment_observation` without the base action, row by row with the same arithmetic: obs
    (n, m) float32, d_hat and previous (n, 6), starts (n,) bool (a zero rate), into out
    (n, m + 6 include_d_hat + 6 include_rate) float32 (tests/test_residual.py compares them)."""
    m = obs.shape[1]
    for i in range(obs.shape[0]):
        for c in range(m):
            out[i, c] = obs[i, c]
        k = m
        if include_d_hat:
            for c in range(6):
                out[i, k + c] = np.float32(_clip100(d_hat[i, c] / D_HAT_SCALE))
            k += 6
        if include_rate:
            for c in range(6):
                rate = 0.0 if starts[i] else (d_hat[i, c] - previous[i, c]) / ctrl_dt
                out[i, k + c] = np.float32(_clip100(rate / D_HAT_RATE_SCALE))


class ObservationExtras:
    """The baseline's values appended to the agent's observation, for n rows (shared by the
    single-env wrapper and the vector adapter so both give the same layout)."""

    def __init__(
        self, base: BaselinePolicy, limits, ctrl_dt: float, include_d_hat, include_base_action, include_d_hat_rate
    ) -> None:
        self.base = base
        self.limits = limits
        self.ctrl_dt = float(ctrl_dt)
        self.include_d_hat = bool(include_d_hat)
        self.include_base_action = bool(include_base_action)
        self.include_d_hat_rate = bool(include_d_hat_rate)
        self.size = extra_size(include_d_hat, include_base_action, include_d_hat_rate)
        self._previous = None

    def append_fused(self, obs: np.ndarray, d_hat: np.ndarray, previous: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """`__call__`'s compiled case for a caller that holds the baseline's arrays (the adapter's
        fused agent step, no base-action extra): obs (n, m) float32 C-contiguous, d_hat the
        baseline's estimates (n, 6) (copied), previous (n, 6) those one control step before (the
        rate's), starts (n,) bool; the same values as `__call__` with `_previous` = previous."""
        if self.size == 0:
            return obs
        d_hat = d_hat.copy()  # kept as the next step's previous
        out = np.empty((obs.shape[0], obs.shape[1] + self.size), dtype=np.float32)
        _extras_into(obs, d_hat, previous, starts, self.ctrl_dt, self.include_d_hat, self.include_d_hat_rate, out)
        if self.include_d_hat_rate:
            self._previous = d_hat
        return out

    def __call__(self, obs: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """obs (n, d) with the extras appended, after `base.observe(obs)`."""
        if self.size == 0:
            return obs
        d_hat = self.base.d_hat
        starts = np.asarray(starts)
        if (  # the batch's common case, compiled (the vector adapter's every agent step)
            not self.include_base_action
            and isinstance(obs, np.ndarray)
            and obs.dtype == np.float32
            and obs.ndim == 2
            and d_hat.shape == (obs.shape[0], 6)
            and starts.shape == (obs.shape[0],)
            and starts.dtype == bool
        ):
            d_hat = np.array(d_hat, dtype=np.float64)  # a copy: kept as the next step's previous
            previous = d_hat
            if self.include_d_hat_rate and self._previous is not None and self._previous.shape == d_hat.shape:
                previous = self._previous
            out = np.empty((obs.shape[0], obs.shape[1] + self.size), dtype=np.float32)
            _extras_into(
                np.ascontiguousarray(obs),
                d_hat,
                np.ascontiguousarray(previous, dtype=np.float64),
                starts,
                self.ctrl_dt,
                self.include_d_hat,
                self.include_d_hat_rate,
                out,
            )
            if self.include_d_hat_rate:
                self._previous = d_hat
            return out
        rate = None
        if self.include_d_hat_rate:
            if self._previous is None or self._previous.shape != d_hat.shape:
                self._previous = d_hat.copy()
            rate = (d_hat - self._previous) / self.ctrl_dt
            rate[starts] = 0.0
            self._previous = d_hat.copy()
        u_base = self.base.act() if self.include_base_action else None
        return augment_observation(obs, d_hat, u_base, self.limits, self.include_d_hat, self.include_base_action, rate)


def observation_space_with(space: gym.spaces.Box, extra: int) -> gym.spaces.Box:
    low = np.concatenate([space.low, np.full(extra, -100.0, np.float32)])
    high = np.concatenate([space.high, np.full(extra, 100.0, np.float32)])
    return gym.spaces.Box(low, high, dtype=np.float32)


def check_action_repeat(action_repeat) -> int:
    if isinstance(action_repeat, bool) or not isinstance(action_repeat, (int, np.integer)):
        raise ValueError(f"action_repeat must be an integer, got {action_repeat!r}")
    if not 1 <= action_repeat <= MAX_ACTION_REPEAT:
        raise ValueError(f"action_repeat must be in [1, {MAX_ACTION_REPEAT}], got {action_repeat}")
    return int(action_repeat)


class ResidualWrapper(gym.Wrapper):
    """Turn a baseline (a base name of `baselines.policy.BASES` or a `BaselinePolicy`) into a
    residual-learning env with one environment (`agents.vec_env.SB3VectorEnv` is the batched one).

    `action_repeat` k > 1 holds each residual for k control steps (the agent acts at 1/k of the
    control rate; the baseline still runs at every control step); the agent's reward is the sum
    over the k steps. An episode that ends inside the k steps ends there; the agent's next
    decision for that environment is on the new episode's first observation. The baseline's
    observer learns the input actually applied (base plus residual) from the environment's
    `last_action` observation entry, so a residual is not mistaken for a disturbance.

    Args:
        env: a UAVPayloadEnv (possibly wrapped: TimeLimit, TrackingMetrics, ...).
        base: the baseline controller (not the oracle, which needs the true disturbance).
        residual: the interface, a key of `RESIDUALS`.
        residual_scale: torque residual: fraction of the authority per channel, in (0, 1].
        setpoint_scale: setpoint residual: m (and m/s) per action unit, scalar or (position, velocity).
        accel_scale: accel residual: m/s^2 per action unit.
        action_repeat: control steps each residual is held for.
        include_d_hat: append the baseline observer's d_hat (6 entries, N / D_HAT_SCALE).
        include_base_action: append the baseline's command as a normalized action (4 entries).
        include_d_hat_rate: append the rate of d_hat (6 entries, N/s / D_HAT_RATE_SCALE).
    """

    def __init__(
        self,
        env: gym.Env,
        base: str | BaselinePolicy = "dobc",
        residual_scale: float | np.ndarray = 0.1,
        include_d_hat: bool = False,
        include_base_action: bool = False,
        residual: str = "torque",
        setpoint_scale: float | np.ndarray = 0.1,
        accel_scale: float | np.ndarray = 1.0,
        action_repeat: int = 1,
        include_d_hat_rate: bool = False,
    ) -> None:
        super().__init__(env)
        self.base = base if isinstance(base, BaselinePolicy) else BaselinePolicy(base, env)
        if self.base.needs_disturbance:
            raise ValueError(f"base {self.base.kind!r} needs the true disturbance; use agents.vec_env.SB3VectorEnv")
        self.limits = self.base.limits
        self.interface = ResidualInterface.make(residual, self.limits, residual_scale, setpoint_scale, accel_scale)
        self.residual_scale = np.broadcast_to(np.asarray(residual_scale, dtype=np.float64), (4,)).copy()
        self.step_size = self.interface.scale if residual == "torque" else None
        self.action_repeat = check_action_repeat(action_repeat)
        ctrl_dt = getattr(env.unwrapped, "ctrl_dt", self.base.ctrl_dt)
        self.extras = ObservationExtras(
            self.base, self.limits, ctrl_dt, include_d_hat, include_base_action, include_d_hat_rate
        )
        self.observation_space = observation_space_with(env.observation_space, self.extras.size)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.interface.action_dim,), np.float32)

    def _augment(self, obs: np.ndarray, episode_start: bool) -> np.ndarray:
        self.base.observe(obs, episode_start=[episode_start])
        return self.extras(np.asarray(obs)[None], np.array([episode_start]))[0]

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.base.reset(1)
        return self._augment(obs, True), info

    def command(self, action: np.ndarray) -> np.ndarray:
        """The environment action for the residual `action` now: float32, in [-1, 1]^4."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.interface.action_dim,) or not np.all(np.isfinite(a)):
            raise ValueError(f"residual action must be {self.interface.action_dim} finite numbers, got {action!r}")
        env_actions, u_base = self.interface.command(self.base, a[None], self.limits)
        self._u_base = u_base[0]
        return env_actions[0]

    def step(self, action):
        total = 0.0
        for _ in range(self.action_repeat):
            env_action = self.command(action)
            u_base = self._u_base
            obs, reward, terminated, truncated, info = self.env.step(env_action)
            total += float(reward)
            info = dict(info)
            info["base_input"] = u_base
            augmented = self._augment(obs, False)
            if terminated or truncated:
                break
        return augmented, total, terminated, truncated, info
