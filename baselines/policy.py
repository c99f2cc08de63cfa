"""The baseline controllers as policies with the stable-baselines3 `predict` signature.

    policy = BaselinePolicy("dobc", env)                    # hand-chosen gains (ControllerGains())
    policy = BaselinePolicy("dobc", env, gains="tuned")     # baselines/tuned/dobc.json
    policy = BaselinePolicy("dobc-tuned", env)              # the same, as one word
    action, _ = policy.predict(obs, episode_start=...)

Bases (`BASES`): "reference", "dobc", "reference-tuned", "dobc-tuned" and "dobc-oracle" (the DOBC
control law with the tuned DOBC gains fed the true disturbance instead of the observer's estimate:
an upper bound, not a realizable controller; it needs `command(obs, disturbance=...)`, which
`agents.vec_env.SB3VectorEnv` supplies).

`predict` works on one observation (36,) or a batch (n, 36) from a vector env; each row gets its
own controller (and observer). The controllers act from the observation alone
(`uav_payload_env.observation.observation_to_state`): the state, the reference and the last
applied action, which the DOBC observer needs as the input held over the last control period.
Set `episode_start` (as `evaluate_policy` does) or call `reset()` at the start of every episode.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uav_payload_env.actuators import ActuatorLimits, action_to_input, input_to_action
from uav_payload_env.observation import observation_to_state
from uav_payload_env.params import UAVParams

from .batched import BatchedDOBCController, BatchedObserver, BatchedOracleController, BatchedReferenceController
from .gains import ControllerGains, TunedGains, load_tuned_gains

__all__ = ["BASELINES", "BASES", "BaselinePolicy", "resolve_base"]

BASELINES = {
    "reference": BatchedReferenceController,
    "dobc": BatchedDOBCController,
    "oracle": BatchedOracleController,
}
# base name -> (controller, default gains, gains file the "tuned" gains come from)
BASES = {
    "reference": ("reference", "default", "reference"),
    "dobc": ("dobc", "default", "dobc"),
    "reference-tuned": ("reference", "tuned", "reference"),
    "dobc-tuned": ("dobc", "tuned", "dobc"),
    "dobc-oracle": ("oracle", "tuned", "dobc"),
}


def resolve_base(kind: str, gains=None) -> tuple[str, ControllerGains, TunedGains | None]:
    """The controller class key, its gains and the gains file (if any) of a base name.

    Args:
        kind: a key of `BASES`.
        gains: None (the base's own: hand-chosen for "reference"/"dobc", tuned for the others),
            "default", "tuned" (the shipped file of the base's controller family), a path to a
            gains file, a `ControllerGains` or a `TunedGains`.
    """
    if kind not in BASES:
        raise ValueError(f"unknown baseline {kind!r}; available: {sorted(BASES)}")
    controller, default_gains, family = BASES[kind]
    if kind.endswith("-tuned") and gains not in (None, "tuned"):
        raise ValueError(f"base {kind!r} uses the tuned gains; pass base {family!r} with gains={gains!r} instead")
    choice = default_gains if gains is None else gains
    if isinstance(choice, ControllerGains):
        return controller, choice, None
    if isinstance(choice, TunedGains):
        return controller, choice.gains, choice
    if isinstance(choice, str) and choice == "default":
        return controller, ControllerGains(), None
    if isinstance(choice, str) and choice == "tuned":
        tuned = load_tuned_gains(family)
    elif isinstance(choice, (str, Path)):
        tuned = load_tuned_gains(Path(choice))
    else:
        raise ValueError(f"gains must be 'default', 'tuned', a path, ControllerGains or TunedGains, got {choice!r}")
    return controller, tuned.gains, tuned


class BaselinePolicy:
    """A Reference, DOBC or oracle controller behind `predict(obs, state, episode_start, deterministic)`.

    The rows of a batch are evaluated in one compiled call (`baselines.batched`), each with its
    own observer and clock; the results equal the scalar controllers to round-off.

    Args:
        kind: a base name of `BASES`.
        env: optional environment to take `ctrl_dt`, `sim_dt`, the actuator limits and the nominal
            parameters from (the unwrapped UAVPayloadEnv, a wrapper of it, or the vector env);
            explicit arguments take precedence.
        params: the model the controller assumes (default: the env's nominal parameters).
        ctrl_dt, sim_dt, limits: as the environment's.
        gains: see `resolve_base`; a gains file of base "dobc" also sets the observer gain.
        observer_gain: the DOBC observer's L (6, 16); default the gains file's design, else
            Eq. 32's.
        controller_kwargs: passed to the controller (yaw_reference, ...).
    """

    def __init__(
        self,
        kind: str = "dobc",
        env=None,
        params: UAVParams | None = None,
        ctrl_dt: float | None = None,
        sim_dt: float | None = None,
        limits: ActuatorLimits | None = None,
        gains=None,
        observer_gain: np.ndarray | None = None,
        **controller_kwargs,
    ) -> None:
        if "gains" in controller_kwargs or "observer" in controller_kwargs:
            raise ValueError("pass gains= and observer_gain= to BaselinePolicy, not a controller object")
        controller, controller_gains, tuned = resolve_base(kind, gains)
        base = getattr(env, "unwrapped", env)
        self.kind = kind
        self.controller_kind = controller
        self.gains = controller_gains
        self.tuned = tuned
        self.params = params or getattr(base, "nominal_params", None) or UAVParams()
        self.ctrl_dt = float(ctrl_dt or getattr(base, "ctrl_dt", 0.01))
        self.sim_dt = float(sim_dt or getattr(base, "sim_dt", 0.002))
        self.limits = limits or getattr(base, "limits", None) or ActuatorLimits()
        if observer_gain is None and controller == "dobc" and tuned is not None and tuned.base == "dobc":
            observer_gain = tuned.observer_gain(self.params)
        self.observer_gain = None if observer_gain is None else np.array(observer_gain, dtype=float)
        self.needs_disturbance = BASELINES[controller].needs_disturbance
        self.controller_kwargs = controller_kwargs
        self.n_envs = 0
        self._controller = None

    def reset(self, n_envs: int | None = None) -> None:
        """Start new episodes for all rows (and set the batch size)."""
        n = self.n_envs if n_envs is None else int(n_envs)
        if n < 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs!r}")
        kwargs = dict(self.controller_kwargs, gains=self.gains)
        kwargs.setdefault("limits", self.limits)
        if self.controller_kind == "dobc":
            kwargs["observer"] = BatchedObserver(n, self.params, L=self.observer_gain, sim_dt=self.sim_dt)
        self._controller = BASELINES[self.controller_kind](n, self.params, **kwargs)
        self._controller.reset()
        self.n_envs = n
        self._times = np.zeros(n)
        self._fresh = np.ones(n, dtype=bool)

    def command(self, obs: np.ndarray, episode_start=None, disturbance: np.ndarray | None = None) -> np.ndarray:
        """Physical command u (n, 4) or (4,) [N, N m] for the observation(s).

        Args:
            obs: observation(s) (36,) or (n, 36).
            episode_start: booleans (n,): rows that start a new episode with this observation.
            disturbance: the true disturbance (d_v, d_p) (n, 6) or (6,) [N] at the observed
                states; required by "dobc-oracle", ignored by the others.
        """
        single = np.ndim(obs) == 1
        self.observe(obs, episode_start, disturbance)
        u = self.act()
        return u[0] if single else u

    def observe(self, obs: np.ndarray, episode_start=None, disturbance: np.ndarray | None = None) -> np.ndarray:
        """First half of `command`: advance every row's observer to the observation(s).

        Returns the references (n, 3, 3) recovered from the observations, which `act` tracks
        unless it is given others. `command(obs)` is `observe(obs)` then `act()`; a setpoint
        residual (`agents.residual`) calls `act(references + offset)` with an offset chosen
        after the current estimate `d_hat` is known.
        """
        obs = np.asarray(obs, dtype=np.float64)
        batch = obs[None] if obs.ndim == 1 else obs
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
        extra = {}
        if self.needs_disturbance:
            if disturbance is None:
                raise ValueError(
                    f"{self.kind!r} needs the true disturbance: call command(obs, disturbance=...) "
                    "or run it in agents.vec_env.SB3VectorEnv, which passes the environment's"
                )
            extra["disturbance"] = np.asarray(disturbance, dtype=np.float64).reshape(n, 6)
        self._controller.observe(self._times.copy(), states, applied_input=applied, **extra)
        self._fresh[:] = False
        self.references = references
        return references

    def act(self, references: np.ndarray | None = None) -> np.ndarray:
        """Second half of `command`: the commands (n, 4) [N, N m] for `references` (n, 3, 3)
        (default: those of the last `observe`)."""
        if self._controller is None:
            raise RuntimeError("act() before observe()")
        return self._controller.act(self.references if references is None else references)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """stable-baselines3 signature: returns (action in [-1, 1]^4 as float32, state).

        Not available for "dobc-oracle", which needs more than the observation (see `command`).
        """
        u = self.command(observation, episode_start)
        return input_to_action(u, self.limits).astype(np.float32), state

    @property
    def d_hat(self) -> np.ndarray:
        """Disturbance used by the rows (n, 6) [N]: the estimate (DOBC), the true one (oracle), 0."""
        if self._controller is None:
            return np.zeros((0, 6))
        if self.needs_disturbance:
            return np.array(getattr(self._controller, "_disturbance", np.zeros((self.n_envs, 6))))
        return np.asarray(getattr(self._controller, "d_hat", np.zeros((self.n_envs, 6))))
