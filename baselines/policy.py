"""The baseline controllers as policies with the stable-baselines3 `predict` signature.

    policy = BaselinePolicy("dobc", env)            # or "reference"
    action, _ = policy.predict(obs, episode_start=...)

`predict` works on one observation (29,) or a batch (n, 29) from a vector env; each row gets its
own controller (and observer). The controllers act from the observation alone
(`uav_payload_env.observation.observation_to_state`): the state, the reference and the last
applied action, which the DOBC observer needs as the input held over the last control period.
Set `episode_start` (as `evaluate_policy` does) or call `reset()` at the start of every episode.
"""

from __future__ import annotations

import numpy as np

from uav_payload_env.actuators import ActuatorLimits, action_to_input, input_to_action
from uav_payload_env.observation import observation_to_state
from uav_payload_env.params import UAVParams

from .batched import BatchedDOBCController, BatchedReferenceController

__all__ = ["BASELINES", "BaselinePolicy"]

BASELINES = {"reference": BatchedReferenceController, "dobc": BatchedDOBCController}


class BaselinePolicy:
    """A Reference or DOBC controller behind `predict(obs, state, episode_start, deterministic)`.

    The rows of a batch are evaluated in one compiled call (`baselines.batched`), each with its
    own observer and clock; the results equal the scalar controllers to round-off.

    Args:
        kind: "reference" or "dobc".
        env: optional environment to take `ctrl_dt`, `sim_dt`, the actuator limits and the nominal
            parameters from (the unwrapped UAVPayloadEnv, a wrapper of it, or the vector env);
            explicit arguments take precedence.
        params: the model the controller assumes (default: the env's nominal parameters).
        ctrl_dt, sim_dt, limits: as the environment's.
        controller_kwargs: passed to the controller (gains, yaw_reference, observer, ...).
    """

    def __init__(
        self,
        kind: str = "dobc",
        env=None,
        params: UAVParams | None = None,
        ctrl_dt: float | None = None,
        sim_dt: float | None = None,
        limits: ActuatorLimits | None = None,
        **controller_kwargs,
    ) -> None:
        if kind not in BASELINES:
            raise ValueError(f"unknown baseline {kind!r}; available: {sorted(BASELINES)}")
        base = getattr(env, "unwrapped", env)
        self.kind = kind
        self.params = params or getattr(base, "nominal_params", None) or UAVParams()
        self.ctrl_dt = float(ctrl_dt or getattr(base, "ctrl_dt", 0.01))
        self.sim_dt = float(sim_dt or getattr(base, "sim_dt", 0.002))
        self.limits = limits or getattr(base, "limits", None) or ActuatorLimits()
        self.controller_kwargs = controller_kwargs
        self.n_envs = 0
        self._controller = None

    def reset(self, n_envs: int | None = None) -> None:
        """Start new episodes for all rows (and set the batch size)."""
        n = self.n_envs if n_envs is None else int(n_envs)
        if n < 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs!r}")
        kwargs = dict(self.controller_kwargs)
        kwargs.setdefault("limits", self.limits)
        if self.kind == "dobc":
            kwargs.setdefault("sim_dt", self.sim_dt)
        self._controller = BASELINES[self.kind](n, self.params, **kwargs)
        self._controller.reset()
        self.n_envs = n
        self._times = np.zeros(n)
        self._fresh = np.ones(n, dtype=bool)

    def command(self, obs: np.ndarray, episode_start=None) -> np.ndarray:
        """Physical command u (n, 4) or (4,) [N, N m] for the observation(s)."""
        obs = np.asarray(obs, dtype=np.float64)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        n = batch.shape[0]
        if n != self.n_envs:
            self.reset(n)
        if episode_start is not None:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), (n,))
            if starts.any():
                self._controller.reset(mask=starts)
                self._times[starts] = 0.0
                self._fresh[starts] = True
        states, references, last_actions = observation_to_state(batch)
        applied = action_to_input(last_actions, self.limits)
        self._times[~self._fresh] += self.ctrl_dt
        u = self._controller(self._times.copy(), states, references, applied_input=applied)
        self._fresh[:] = False
        return u[0] if single else u

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """stable-baselines3 signature: returns (action in [-1, 1]^4 as float32, state)."""
        u = self.command(observation, episode_start)
        return input_to_action(u, self.limits).astype(np.float32), state

    @property
    def d_hat(self) -> np.ndarray:
        """Disturbance estimates of the rows (n, 6) [N] (zeros for the Reference controller)."""
        if self._controller is None:
            return np.zeros((0, 6))
        return np.asarray(getattr(self._controller, "d_hat", np.zeros((self.n_envs, 6))))
