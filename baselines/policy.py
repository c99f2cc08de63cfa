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
A row's episode starts where `episode_start` says (as `evaluate_policy` passes it), or, without
it, at an observation whose progress entry (t / mission duration) is 0: an episode's first, as
`reset()` returns it (or gymnasium's autoreset in a vector env), so that a policy reused for the
next episode starts it afresh.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uav_payload_env.actuators import ActuatorLimits
from uav_payload_env.config import resolve_params
from uav_payload_env.observation import OBS_DIM, OBS_FIELDS, OBS_SCALE
from uav_payload_env.params import UAVParams

from .batched import BatchedDOBCController, BatchedObserver, BatchedOracleController, BatchedReferenceController
from .gains import ControllerGains, TunedGains, load_tuned_gains
from .kernels.policy import (
    MODE_DOBC,
    MODE_ORACLE,
    MODE_REFERENCE,
    PolicyArrays,
    policy_act_rows,
    policy_observe_rows,
    policy_observe_selected,
    policy_predict_rows,
)

__all__ = ["BASELINES", "BASES", "BaselinePolicy", "resolve_base"]

OBS_SCALE_ARRAY = np.ascontiguousarray(OBS_SCALE, dtype=np.float64)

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

PROGRESS_INDEX = OBS_FIELDS["progress"][0]  # t / mission duration: 0 at an episode's first observation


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


_ENV_SETTINGS = ("ctrl_dt", "sim_dt", "limits", "nominal_params")


def _env_settings(env) -> dict:
    """ctrl_dt, sim_dt, limits and nominal_params of `env`: a UAVPayloadEnv or UAVPayloadVectorEnv
    (or a wrapper of one), or a gymnasium or stable-baselines3 vector env of UAVPayloadEnvs (read
    with get_attr, and the same in every environment). ValueError for any other env: a policy
    built from an env it cannot read would fly at the default control rate and model in silence."""
    if env is None:
        return {}
    base = getattr(env, "unwrapped", env)
    if all(hasattr(base, name) for name in _ENV_SETTINGS):
        return {name: getattr(base, name) for name in _ENV_SETTINGS}
    get_attr = getattr(env, "get_attr", None)
    if callable(get_attr):
        try:
            values = {name: get_attr(name) for name in _ENV_SETTINGS}
        except AttributeError:
            values = None
        if values is not None:
            differ = [name for name, per_env in values.items() if any(v != per_env[0] for v in per_env[1:])]
            if differ:
                raise ValueError(f"the environments of {type(env).__name__} differ in {differ}: one BaselinePolicy "
                                 "runs one controller model; build one per environment")  # fmt: skip
            return {name: per_env[0] for name, per_env in values.items()}
    raise ValueError(
        f"BaselinePolicy cannot read {', '.join(_ENV_SETTINGS)} from {type(env).__name__}: pass a UAVPayloadEnv, "
        "a UAVPayloadVectorEnv, a gymnasium or stable-baselines3 vector env of them, or env=None and the settings"
    )


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


class BaselinePolicy:
    """A Reference, DOBC or oracle controller behind `predict(obs, state, episode_start, deterministic)`.

    The rows of a batch are evaluated in one compiled call (`baselines.kernels.policy`), each with its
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
        settings = _env_settings(env)
        mode = getattr(getattr(env, "unwrapped", env), "action_mode", "inputs") if env is not None else "inputs"
        if mode != "inputs":
            raise ValueError(
                f"BaselinePolicy commands the paper's inputs U1-U4, but the environment's action_mode is {mode!r}; "
                "make it with action_mode='inputs' (the default)"
            )
        self.kind = kind
        self.controller_kind = controller
        self.gains = controller_gains
        self.tuned = tuned
        self.params = resolve_params(params, settings.get("nominal_params", UAVParams()))
        self.ctrl_dt = _positive("ctrl_dt", settings.get("ctrl_dt", 0.01) if ctrl_dt is None else ctrl_dt)
        self.sim_dt = _positive("sim_dt", settings.get("sim_dt", 0.002) if sim_dt is None else sim_dt)
        ratio = self.ctrl_dt / self.sim_dt
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6 * round(ratio):  # float32 settings pass
            raise ValueError(f"ctrl_dt ({self.ctrl_dt!r}) must be a whole multiple of sim_dt ({self.sim_dt!r})")
        self.limits = settings.get("limits", ActuatorLimits()) if limits is None else limits
        if not isinstance(self.limits, ActuatorLimits):
            raise ValueError(f"limits must be an ActuatorLimits, got {type(self.limits).__name__} {self.limits!r}")
        for name, value in controller_kwargs.items():
            if isinstance(value, (int, float, np.floating)) and not isinstance(value, bool) and not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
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
        self._no_starts = np.zeros(n, dtype=bool)
        self._one_start = np.ones(1, dtype=bool)
        # The compiled pass's arrays: the policy's, the controller's and its observer's own (a
        # stand-in observer without one) around X, R and D, which each `observe` makes anew.
        ctrl = self._controller.kernel_arrays()
        if self.controller_kind == "dobc":
            observer = self._controller.observer.kernel_arrays()
        else:
            observer = BatchedObserver(1, self.params, sim_dt=self.sim_dt).kernel_arrays()
        arrays = PolicyArrays(
            mode={"reference": MODE_REFERENCE, "dobc": MODE_DOBC, "oracle": MODE_ORACLE}[self.controller_kind],
            ctrl_dt=self.ctrl_dt,
            policy_fresh=self._fresh,
            times=self._times,
            controller_fresh=ctrl.fresh,
            controller_t=ctrl.t,
            controller_u=ctrl.u,
            needs_init=ctrl.needs_init,
            hover_thrust=self.params.hover_thrust,
            **observer._asdict(),
            obs_scale=OBS_SCALE_ARRAY,
            limits=ctrl.limits,
            X=None,
            R=None,
            D=None,
            applied=np.empty((n, 4)),
            advance=np.empty(n, dtype=bool),
            params=np.ascontiguousarray(ctrl.params.reshape(1, -1)),
            gains=ctrl.gains,
            yaw=ctrl.yaw,
            U=np.zeros((n, 4)),
            attitude=ctrl.attitude,
        )
        x = PolicyArrays._fields.index("X")  # X, R, D
        self._arrays_head, self._arrays_tail = arrays[:x], arrays[x + 3 :]
        self._arrays = None  # the members of the last observation's `PolicyArrays`, a plain tuple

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

        One compiled pass over the rows (`baselines.kernels.policy.policy_observe_rows`) on the
        controller's and observer's own state arrays; a single observation pays no batch set-up.
        """
        batch, starts = self._next_observation(obs, episode_start, disturbance)
        policy_observe_rows(batch, starts, self._arrays)
        return self.references

    def _next_observation(self, obs, episode_start, disturbance) -> tuple[np.ndarray, np.ndarray]:
        """An observation's checks and arrays before its compiled pass: the batch (n, 36) and the
        rows' episode starts (n,), with the observation's new X, R and D in the kernel arrays
        (filled by the pass)."""
        obs = np.asarray(obs)
        batch = obs[None] if obs.ndim == 1 else obs
        if batch.ndim != 2 or batch.shape[1] < OBS_DIM:
            raise ValueError(f"observation must have shape ({OBS_DIM},) or (n, {OBS_DIM}), got {obs.shape}")
        n = batch.shape[0]
        if n != self.n_envs:
            self.reset(n)
        if batch.dtype != np.float32 and batch.dtype != np.float64:
            batch = batch.astype(np.float64)
        batch = np.ascontiguousarray(batch[:, :OBS_DIM])
        if not np.isfinite(batch).all():
            bad = np.flatnonzero(~np.isfinite(batch).all(axis=1))
            raise ValueError(f"observations must be finite: rows {bad[:8].tolist()} hold NaN or inf")
        if episode_start is None:  # an episode's first observation: its progress entry t / duration is 0
            if n == 1:
                starts = self._one_start if batch[0, PROGRESS_INDEX] == 0.0 else self._no_starts
            else:
                starts = np.ascontiguousarray(batch[:, PROGRESS_INDEX] == 0.0)
        else:
            starts = np.ascontiguousarray(np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), (n,)))
        if self.needs_disturbance:
            if disturbance is None:
                raise ValueError(
                    f"{self.kind!r} needs the true disturbance: call command(obs, disturbance=...) "
                    "or run it in agents.vec_env.SB3VectorEnv, which passes the environment's"
                )
            D = np.array(np.broadcast_to(np.asarray(disturbance, dtype=np.float64).reshape(n, 6), (n, 6)))
        else:
            D = np.empty((n, 6))
        X = np.empty((n, 16))
        R = np.empty((n, 3, 3))
        self._arrays = (*self._arrays_head, X, R, D, *self._arrays_tail)
        self._controller.record_observation(X, D)
        self.references = R
        return batch, starts

    def kernel_arrays(self) -> PolicyArrays:
        """Everything a compiled step needs to run this policy row by row (`agents.held_step`): the
        policy's, its controller's and its observer's arrays, with the X, R and D of the last
        `observe` (all updated in place) and the commands U (n, 4) a compiled step writes. Only
        after an `observe`, and not for the oracle (whose disturbance comes from outside)."""
        if self._controller is None or self._controller.observed_state is None:
            raise RuntimeError("kernel_arrays() before observe()")
        if self.needs_disturbance:
            raise ValueError(f"{self.kind!r} takes its disturbance from the caller; it has no kernel arrays")
        return PolicyArrays(*self._arrays)

    def restart_rows(self, obs: np.ndarray, rows: np.ndarray) -> None:
        """Start new episodes in `rows` (indices) from their observations obs[rows] (obs (n, >= 36)),
        leaving the other rows as they are: `observe(obs, episode_start=...)` for those rows only.
        The arrays of the last `observe` are updated in place."""
        if self._controller is None or self._controller.observed_state is None:
            raise RuntimeError("restart_rows() before observe()")
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        batch = np.ascontiguousarray(np.asarray(obs)[:, :OBS_DIM])
        policy_observe_selected(rows, batch, np.ones(self.n_envs, dtype=bool), self._arrays)

    def act(self, references: np.ndarray | None = None, as_action: bool = False) -> np.ndarray:
        """Second half of `command`: the commands (n, 4) [N, N m] for `references` (n, 3, 3)
        (default: those of the last `observe`); as normalized float32 actions with `as_action`."""
        U, actions = self.act_both(references)
        return actions if as_action else U

    def act_both(self, references: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """`act`'s commands (n, 4) [N, N m] and the same as normalized float32 actions, from one
        compiled pass (`baselines.kernels.policy.policy_act_rows`)."""
        if self._controller is None or self._controller.observed_state is None:
            raise RuntimeError("act() before observe()")
        n = self.n_envs
        R = self.references
        if references is not None:
            R = np.asarray(references, dtype=np.float64)
            if R.shape != (n, 3, 3):
                raise ValueError(f"references must have shape ({n}, 3, 3), got {R.shape}")
            R = np.ascontiguousarray(R)
        U = np.empty((n, 4))
        actions = np.empty((n, 4), dtype=np.float32)
        policy_act_rows(self._arrays, R, U, actions)
        return U, actions

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """stable-baselines3 signature: returns (action in [-1, 1]^4 as float32, state).

        Not available for "dobc-oracle", which needs more than the observation (see `command`).
        `observe` then `act(as_action=True)`, in one compiled pass.
        """
        single = np.ndim(observation) == 1
        batch, starts = self._next_observation(observation, episode_start, None)
        actions = np.empty((self.n_envs, 4), dtype=np.float32)
        policy_predict_rows(batch, starts, self._arrays, np.empty((self.n_envs, 4)), actions)
        return (actions[0] if single else actions), state

    @property
    def d_hat(self) -> np.ndarray:
        """Disturbance used by the rows (n, 6) [N]: the estimate (DOBC), the true one (oracle), 0."""
        if self._controller is None:
            return np.zeros((0, 6))
        used = self._controller.disturbance_used
        if used is not None:  # what the last observe() gave the control law
            return used.copy()
        return np.asarray(getattr(self._controller, "d_hat", np.zeros((self.n_envs, 6))))
