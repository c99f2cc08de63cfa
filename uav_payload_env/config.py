"""The environment's configuration, validated and built once (`EnvConfig.build`).

`UAVPayloadEnv` and `UAVPayloadVectorEnv` take the same arguments; both turn them into one frozen
`EnvConfig`, which also holds what the compiled kernels read (the packed limits, reward weights
and termination bounds, and the default trajectory's reference on the control grid), so neither
env rebuilds them and the vector env copies nothing from a template env. `ConfigAttributes` gives
both envs the settings as read-only attributes (`env.ctrl_dt`, `env.limits`, ...).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .actuators import ActuatorLimits, RateLoop, input_to_action
from .bounds import MAX_MISSION_STEPS, MAX_SUBSTEPS, REFERENCE_BOUND
from .kernels.env_step import BOUND_POSITION_ERROR, BOUND_SWING, BOUND_TILT, N_BOUNDS
from .observation import PREVIEW_TIMES
from .params import UAVParams
from .randomization import DomainRandomization
from .trajectories import make_trajectory
from .wind.models import make_wind

__all__ = [
    "SETTINGS",
    "ConfigAttributes",
    "EnvConfig",
    "RewardWeights",
    "preview_steps",
    "reference_grid",
    "resolve_params",
]

# The initial-state noise's half-width for angles and velocities, per unit of initial_noise.
NOISE_ANGLE_SCALE = 0.2


class RewardWeights:
    """Weights of the reward terms (see `UAVPayloadEnv` docstring).

    With `position_scale` 0 (the "tracking" reward) the tracking term is -tracking |e|; with a
    position scale sigma > 0 (the "bounded" reward) it is +tracking (1 - tanh(|e| / sigma)) [m].
    """

    def __init__(
        self,
        tracking: float = 1.0,
        swing: float = 0.5,
        effort: float = 0.01,
        termination: float = 100.0,
        position_scale: float = 0.0,
    ):
        for name, value in (
            ("tracking", tracking),
            ("swing", swing),
            ("effort", effort),
            ("termination", termination),
            ("position_scale", position_scale),
        ):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"reward weight {name} must be a finite number >= 0, got {value!r}")
        self.tracking, self.swing, self.effort, self.termination = map(float, (tracking, swing, effort, termination))
        self.position_scale = float(position_scale)

    @classmethod
    def bounded(cls, **overrides) -> RewardWeights:
        """The "bounded" reward: 1 - tanh(|e| / 0.5 m) less 0.1 (alpha^2 + beta^2) and 0.1 ||a -
        a_hover||^2, no termination penalty; each step's reward lies in [-0.75, 1]. In the rates mode
        the effort term is mostly the commanded body rates: 0.1 per unit (4 rad/s of roll), which
        keeps the policy's rotations gentle (with 0.01 it learnt to tilt past the 60 deg limit)."""
        return cls(**{"tracking": 1.0, "swing": 0.1, "effort": 0.1, "termination": 0.0, "position_scale": 0.5,
                      **overrides})  # fmt: skip

    def as_array(self) -> np.ndarray:
        """The weights in the order of the reward terms (`kernels.env_step.REWARD_TERMS`), then the
        position scale, shape (5,)."""
        return np.array([self.tracking, self.swing, self.effort, self.termination, self.position_scale])

    def to_dict(self) -> dict:
        return dict(
            tracking=self.tracking,
            swing=self.swing,
            effort=self.effort,
            termination=self.termination,
            position_scale=self.position_scale,
        )


def _from_spec(cls, spec, names: list[str], argument: str, what: str):
    """An instance of cls from None (the defaults), an instance, or a dict of some of `names`."""
    if spec is None:
        return cls()
    if isinstance(spec, cls):
        return spec
    if isinstance(spec, Mapping):
        unknown = sorted(set(spec) - set(names))
        if unknown:
            raise ValueError(f"unknown {what} {unknown}; available: {names}")
        return cls(**spec)
    raise ValueError(
        f"{argument} must be {'an' if cls.__name__[0] in 'AEIOU' else 'a'} {cls.__name__}, a dict of its fields "
        f"or None, got {type(spec).__name__} {spec!r}"
    )


def _limits(spec) -> ActuatorLimits:
    return _from_spec(
        ActuatorLimits, spec, [f.name for f in dataclasses.fields(ActuatorLimits)], "limits", "actuator limits"
    )


_WEIGHT_NAMES = ["tracking", "swing", "effort", "termination", "position_scale"]
REWARDS = ("tracking", "bounded")
ACTION_MODES = ("inputs", "rates", "attitude")


def _reward_weights(spec, reward: str = "tracking") -> RewardWeights:
    """The weights of `reward` ("tracking": `RewardWeights()`, "bounded": `RewardWeights.bounded()`)
    with the overrides of a dict spec, or a RewardWeights as given."""
    if reward not in REWARDS:
        raise ValueError(f"reward must be one of {list(REWARDS)}, got {reward!r}")
    if reward == "bounded" and (spec is None or isinstance(spec, Mapping)):
        unknown = sorted(set(spec or {}) - set(_WEIGHT_NAMES))
        if unknown:
            raise ValueError(f"unknown reward weights {unknown}; available: {_WEIGHT_NAMES}")
        return RewardWeights.bounded(**(spec or {}))
    return _from_spec(RewardWeights, spec, _WEIGHT_NAMES, "reward_weights", "reward weights")


def _rate_loop(spec) -> RateLoop:
    return _from_spec(
        RateLoop, spec, ["gain", "rate_limits", "attitude_gain", "tilt_limit"], "rate_loop", "rate-loop settings"
    )


def resolve_params(spec, base: UAVParams) -> UAVParams:
    """`UAVParams` from a spec: None gives `base`, a UAVParams itself, a dict overrides `base`.

    Raises:
        ValueError: for an unknown parameter name or another kind of spec.
    """
    if spec is None:
        return base
    if isinstance(spec, UAVParams):
        return spec
    if isinstance(spec, Mapping):
        unknown = set(spec) - set(base.to_dict())
        if unknown:
            raise ValueError(f"unknown parameter names {sorted(unknown)}; available: {sorted(base.to_dict())}")
        return base.replace(**spec)
    raise ValueError(f"params must be UAVParams, a dict of overrides or None, got {spec!r}")


def preview_steps(ctrl_dt: float) -> tuple[int, ...]:
    """Control steps ahead of each preview time (observation entries 29-34)."""
    return tuple(round(t / ctrl_dt) for t in PREVIEW_TIMES)


def reference_grid(trajectory, ctrl_dt: float) -> np.ndarray:
    """r_d and its derivatives at t_k = k ctrl_dt over the mission plus the preview horizon.

    Raises:
        ValueError: if the mission is longer than ``bounds.MAX_MISSION_STEPS`` control steps (the
            grid would not fit in memory), a sample is not finite or a position is beyond
            ``bounds.REFERENCE_BOUND`` (then the errors, metrics and observations could not stay
            finite).
    """
    try:
        duration = float(trajectory.duration)
    except (TypeError, ValueError):
        duration = math.nan
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(
            f"trajectory {trajectory!r}: duration must be a positive number of seconds, got {trajectory.duration!r}"
        )
    if duration / ctrl_dt > MAX_MISSION_STEPS:
        raise ValueError(
            f"mission duration / ctrl_dt = {duration:g} s / {ctrl_dt:g} s = {duration / ctrl_dt:.3g} control steps, "
            f"beyond the limit of {MAX_MISSION_STEPS:,} (uav_payload_env.bounds)"
        )
    n = math.ceil((duration + max(PREVIEW_TIMES)) / ctrl_dt) + 2
    grid = np.asarray(trajectory.evaluate(np.arange(n) * ctrl_dt), dtype=np.float64)
    if grid.shape != (n, 3, 3):
        raise ValueError(f"trajectory {trajectory!r}: evaluate(t) must return shape (n, 3, 3), got {grid.shape}")
    if not np.all(np.isfinite(grid)):
        raise ValueError(f"trajectory {trajectory!r}: the reference (position, velocity, acceleration) is not finite")
    if np.max(np.abs(grid[:, 0])) > REFERENCE_BOUND:
        raise ValueError(
            f"trajectory {trajectory!r}: reference positions reach {np.max(np.abs(grid[:, 0])):.3g} m, "
            f"beyond the bound {REFERENCE_BOUND:g} m (uav_payload_env.bounds)"
        )
    return grid


def _read_only(array) -> np.ndarray:
    out = np.array(array, dtype=np.float64)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class EnvConfig:
    """Validated settings of an environment and the arrays its kernels read (build with `build`).

    Attributes:
        ctrl_dt, sim_dt: control period and RK5 step [s]; n_substeps = ctrl_dt / sim_dt.
        nominal_params: the parameters before randomization.
        trajectory: the default reference trajectory.
        wind_model: the wind model built from the spec (a single env resets and samples this
            object; the vector env gives each environment a copy).
        randomization: DomainRandomization or None.
        initial_noise: scale of the initial-state noise (0: none): positions uniform within
            +-initial_noise [m], angles and velocities within +-NOISE_ANGLE_SCALE initial_noise
            [rad, m/s, rad/s]; below min(max_tilt, max_swing) / NOISE_ANGLE_SCALE, so that no start
            lies beyond the tilt or swing limits.
        limits: ActuatorLimits; reward_weights: RewardWeights.
        max_tilt, max_swing [rad], max_position_error [m]: termination bounds.
        hover_action: the action that holds the nominal hover thrust, (4,).
        limits_array: `limits.as_array()`; weights_array: `reward_weights.as_array()`;
            bounds_array: (N_BOUNDS,) at `kernels.env_step.BOUND_*`.
        nominal_grid: the default trajectory on the control grid (`reference_grid`).
        preview_steps: control steps ahead of each preview time.
        action_mode: "inputs" (the paper's U1-U4), "rates" (collective thrust and body rates
            through `rate_loop`) or "attitude" (thrust, roll, pitch and yaw rate through its
            attitude and rate loops); the argument may also be a RateLoop, or a dict of its fields,
            for the rates mode with that loop; reward: "tracking" or "bounded" (`RewardWeights`).
        rate_loop: the `actuators.RateLoop` of the rates and attitude modes; rate_loop_array: its
            packing with the nominal hover thrust and the mode (shape (0,) in the inputs mode: the
            kernels' mode flag).
        initial_reference: `trajectory.evaluate(0.0)`, kept for the resets on the default
            trajectory (None: evaluated at each reset).
    """

    ctrl_dt: float
    sim_dt: float
    n_substeps: int
    nominal_params: UAVParams
    trajectory: Any
    wind_model: Any
    randomization: DomainRandomization | None
    initial_noise: float
    limits: ActuatorLimits
    reward_weights: RewardWeights
    max_tilt: float
    max_swing: float
    max_position_error: float
    hover_action: np.ndarray
    limits_array: np.ndarray
    weights_array: np.ndarray
    bounds_array: np.ndarray
    nominal_grid: np.ndarray
    preview_steps: tuple[int, ...]
    initial_reference: np.ndarray | None = None
    action_mode: str = "inputs"
    reward: str = "tracking"
    rate_loop: RateLoop = dataclasses.field(default_factory=RateLoop)
    rate_loop_array: np.ndarray = dataclasses.field(default_factory=lambda: np.empty(0))

    @classmethod
    def build(
        cls,
        trajectory: Any = "paper",
        wind: Any = "paper",
        params: UAVParams | Mapping | None = None,
        ctrl_dt: float = 0.01,
        sim_dt: float = 0.002,
        randomize: Any = None,
        initial_noise: float = 0.0,
        limits: ActuatorLimits | None = None,
        reward_weights: RewardWeights | Mapping | None = None,
        max_tilt: float = math.radians(60.0),
        max_swing: float = math.radians(75.0),
        max_position_error: float = 5.0,
        action_mode: str | RateLoop = "inputs",
        reward: str = "tracking",
    ) -> EnvConfig:
        """Validate the `UAVPayloadEnv` arguments (except render_mode) and build the configuration.

        Raises:
            ValueError: naming the argument, for any invalid one.
        """
        for name, value in (
            ("ctrl_dt", ctrl_dt),
            ("sim_dt", sim_dt),
            ("initial_noise", initial_noise),
            ("max_tilt", max_tilt),
            ("max_swing", max_swing),
            ("max_position_error", max_position_error),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"{name} must be a real number, got {value!r}")
        for name, value in (("ctrl_dt", ctrl_dt), ("sim_dt", sim_dt)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
        n_sub = round(ctrl_dt / sim_dt)
        if n_sub < 1 or abs(n_sub * sim_dt - ctrl_dt) > 1e-9 * ctrl_dt:
            raise ValueError(f"ctrl_dt={ctrl_dt} must be a whole multiple of sim_dt={sim_dt}")
        if n_sub > MAX_SUBSTEPS:
            raise ValueError(
                f"ctrl_dt / sim_dt = {ctrl_dt} / {sim_dt} = {n_sub} substeps, beyond the limit of "
                f"{MAX_SUBSTEPS:,} (uav_payload_env.bounds)"
            )
        if not (math.isfinite(initial_noise) and initial_noise >= 0):
            raise ValueError(f"initial_noise must be >= 0, got {initial_noise!r}")
        if not (0 < max_tilt < math.pi / 2):
            raise ValueError(f"max_tilt must be in (0, pi/2) rad, got {max_tilt!r}")
        if not (0 < max_swing < math.pi / 2):
            raise ValueError(f"max_swing must be in (0, pi/2) rad, got {max_swing!r}")
        if not (math.isfinite(max_position_error) and max_position_error > 0):
            raise ValueError(f"max_position_error must be positive, got {max_position_error!r}")
        if NOISE_ANGLE_SCALE * initial_noise >= min(max_tilt, max_swing):  # as options["initial_state"]
            raise ValueError(
                f"initial_noise={initial_noise!r} draws start angles within +-{NOISE_ANGLE_SCALE * initial_noise:.3g} "
                f"rad, which can start beyond the tilt or swing limits (max_tilt {max_tilt:.3g}, max_swing "
                f"{max_swing:.3g} rad); it must be below {min(max_tilt, max_swing) / NOISE_ANGLE_SCALE:.3g}"
            )
        ctrl_dt = float(ctrl_dt)
        nominal_params = resolve_params(params, UAVParams())
        trajectory = make_trajectory(trajectory)
        wind_model = make_wind(wind)
        randomization = DomainRandomization.from_spec(randomize)
        limits = _limits(limits)
        loop = RateLoop()
        if isinstance(action_mode, RateLoop):  # the rates mode with this loop
            action_mode, loop = "rates", action_mode
        elif isinstance(action_mode, Mapping) and set(action_mode) <= {
            "gain",
            "rate_limits",
            "attitude_gain",
            "tilt_limit",
        }:
            action_mode, loop = "rates", _rate_loop(action_mode)
        elif not isinstance(action_mode, str) or action_mode not in ACTION_MODES:
            raise ValueError(
                f"action_mode must be one of {list(ACTION_MODES)}, a RateLoop or a dict of its fields, got {action_mode!r}"
            )
        reward_weights = _reward_weights(reward_weights, reward)
        bounds_array = np.empty(N_BOUNDS)
        bounds_array[BOUND_TILT] = max_tilt
        bounds_array[BOUND_SWING] = max_swing
        bounds_array[BOUND_POSITION_ERROR] = max_position_error
        return cls(
            ctrl_dt=ctrl_dt,
            sim_dt=float(sim_dt),
            n_substeps=n_sub,
            nominal_params=nominal_params,
            trajectory=trajectory,
            wind_model=wind_model,
            randomization=randomization,
            initial_noise=float(initial_noise),
            limits=limits,
            reward_weights=reward_weights,
            max_tilt=float(max_tilt),
            max_swing=float(max_swing),
            max_position_error=float(max_position_error),
            hover_action=(
                input_to_action(np.array([nominal_params.hover_thrust, 0, 0, 0]), limits)
                if action_mode == "inputs"
                else np.zeros(4)  # a_1 = 0: the nominal hover thrust; zero body rates or level
            ),
            limits_array=limits.as_array(),
            weights_array=reward_weights.as_array(),
            bounds_array=bounds_array,
            nominal_grid=reference_grid(trajectory, ctrl_dt),  # validated here, reused at resets
            preview_steps=preview_steps(ctrl_dt),
            initial_reference=_read_only(trajectory.evaluate(0.0)),
            action_mode=action_mode,
            reward=reward,
            rate_loop=loop,
            rate_loop_array=(
                _read_only(loop.as_array(-nominal_params.hover_thrust, attitude=action_mode == "attitude"))
                if action_mode != "inputs"
                else np.empty(0)
            ),
        )


# The settings both envs show as attributes, read from their `config`.
SETTINGS = (
    "ctrl_dt",
    "sim_dt",
    "n_substeps",
    "nominal_params",
    "trajectory",
    "wind_model",
    "randomization",
    "initial_noise",
    "limits",
    "reward_weights",
    "max_tilt",
    "max_swing",
    "max_position_error",
    "hover_action",
    "action_mode",
    "reward",
    "rate_loop",
)


class ConfigAttributes:
    """Read-only attributes `SETTINGS` (env.ctrl_dt, env.limits, ...) of the env's `config`."""

    config: EnvConfig


for _name in SETTINGS:  # one property per setting, so the list above is the only place they are named
    setattr(ConfigAttributes, _name, property(lambda self, _name=_name: getattr(self.config, _name)))
del _name
