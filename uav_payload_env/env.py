"""Gymnasium environment of the nonlinear RK5 model (glue only: the settings come from `config`).

A step scales the action, samples the wind (`wind`), integrates the plant with the compiled
kernels (`kernels.dynamics.step_single`, the compiled counterpart of `dynamics` and
`simulation.plant_step`) and computes the observation, drag, termination and reward in one more
compiled call (`kernels.env_step.post_step_into`); the reference comes from `trajectories`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from .actuators import ActuatorLimits, RateLoop, action_to_input
from .bounds import STATE_BOUND
from .config import NOISE_ANGLE_SCALE, ConfigAttributes, EnvConfig, RewardWeights, reference_grid, resolve_params
from .dynamics import payload_position
from .kernels.dynamics import WORK_SHAPE, step_single
from .kernels.env_step import REASON_CODES, REWARD_TERMS, action_to_input_into, post_step_into, preview_into
from .kernels.rate_loop import integrate_rates
from .observation import OBS_BOUND, OBS_DIM, OBS_SCALE, build_observation, fill_preview
from .params import UAVParams
from .trajectories import make_trajectory
from .wind.drag import disturbance_forces
from .wind.models import make_wind

__all__ = ["RESET_OPTIONS", "RewardWeights", "TerminationReason", "UAVPayloadEnv", "action_space", "observation_space"]


class TerminationReason(enum.Enum):
    """Why an episode ended early (`info["termination_reason"]`)."""

    NONE = "none"
    TILT = "tilt beyond the limit: the UAV is tipping over"
    PAYLOAD_SWING = "payload swing approaching the alpha = +-90 deg singularity of the coordinates"
    POSITION_ERROR = "position error beyond the bound"
    NON_FINITE = "non-finite or diverging state (an entry beyond 1e6): numerical failure"

    def __str__(self) -> str:
        return self.value


RESET_OPTIONS = ("initial_state", "wind", "params", "trajectory")
_REASONS = tuple(TerminationReason[name] for name in REASON_CODES)
OBS_SCALE_ARRAY = np.array(OBS_SCALE)


def action_space() -> gym.spaces.Box:
    """The action space of one environment: Box(-1, 1, (4,), float32)."""
    return gym.spaces.Box(-1.0, 1.0, (4,), np.float32)


def observation_space() -> gym.spaces.Box:
    """The observation space of one environment: Box(-OBS_BOUND, OBS_BOUND, (OBS_DIM,), float32)."""
    return gym.spaces.Box(-OBS_BOUND, OBS_BOUND, (OBS_DIM,), np.float32)


def as_real_array(value, name: str) -> np.ndarray:
    """value as float64; ValueError naming `name` for complex numbers (numpy would drop the
    imaginary part with only a warning) or anything that is not a number."""
    array = np.asarray(value)
    if array.dtype.kind == "c" or (array.dtype == object and any(isinstance(v, complex) for v in array.flat)):
        raise ValueError(f"{name} must be real numbers, got complex values {value!r}")
    if array.dtype.kind in "USVM" or (  # strings numpy would parse, None it would read as NaN
        array.dtype == object and not all(isinstance(v, (int, float, np.number)) for v in array.flat)
    ):
        raise ValueError(f"{name} must be real numbers, got {value!r}")
    try:
        return np.asarray(array, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be real numbers, got {value!r}") from error


# The initial-state noise per unit of `initial_noise`: 1 m on the position, 0.2 elsewhere.
_NOISE_SHAPE = np.concatenate([np.ones(3), NOISE_ANGLE_SCALE * np.ones(5), NOISE_ANGLE_SCALE * np.ones(8)])
_NOISE_SHAPE.setflags(write=False)


def sample_episode(config: EnvConfig, rng: np.random.Generator, options: Mapping | None, wind_model):
    """Draw what an episode starts from, in a fixed order (same seed, same episode).

    `config` is the environment's configuration (single or vector env); `wind_model` is the wind
    object this environment owns. Order of the draws from `rng`: domain randomization,
    initial-state noise, then the wind model's own draws in its reset.

    Returns:
        (params, trajectory, wind, x0).
    """
    options = {} if options is None else dict(options)
    unknown = set(options) - set(RESET_OPTIONS)
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; available: {list(RESET_OPTIONS)}")
    trajectory = make_trajectory(options["trajectory"]) if "trajectory" in options else config.trajectory
    wind = make_wind(options["wind"]) if "wind" in options else wind_model
    params = config.nominal_params
    if config.randomization is not None:
        params = config.randomization.sample(rng, params)
    if "params" in options:
        params = resolve_params(options["params"], params)
    if trajectory is config.trajectory and config.initial_reference is not None:
        start = config.initial_reference  # the same call's result, kept
    else:
        start = trajectory.evaluate(0.0)
    if "initial_state" in options:
        x0 = np.array(options["initial_state"], dtype=np.float64)
        if x0.shape != (16,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"options['initial_state'] must be 16 finite numbers, got {options['initial_state']!r}")
        if np.max(np.abs(x0)) > STATE_BOUND:
            raise ValueError(
                f"options['initial_state'] entries must lie within +-{STATE_BOUND:g} (m, rad, m/s, rad/s; "
                f"uav_payload_env.bounds), got {np.max(np.abs(x0)):.3g}"
            )
        if max(abs(x0[6]), abs(x0[7])) >= config.max_swing or max(abs(x0[3]), abs(x0[4])) >= config.max_tilt:
            raise ValueError("options['initial_state'] starts beyond the tilt or swing limits")
    else:
        x0 = np.zeros(16)
        x0[:3] = start[0]
        if config.initial_noise > 0:
            x0 += rng.uniform(-1.0, 1.0, 16) * (_NOISE_SHAPE * config.initial_noise)
    wind.reset(rng, config.sim_dt)
    return params, trajectory, wind, x0


class UAVPayloadEnv(ConfigAttributes, gym.Env):
    """A multirotor carrying a payload on a rigid rod tracks a reference trajectory in wind.

    ## Description
    The nonlinear Euler-Lagrange model of the paper (8 generalized coordinates q = (x, y, z, phi,
    theta, psi, alpha, beta), Eq. 13) is integrated with fixed-step RK5 (Dormand-Prince) at
    `sim_dt`; the action is held over the `ctrl_dt / sim_dt` substeps. Wind drag (Eq. 31, sign
    corrected) acts on the UAV and on the payload from the wind at each. Frames: inertial
    (i, j, k) with **k pointing down** (altitude is -z); Euler angles yaw-pitch-roll (Eq. 1); the
    payload hangs at r + l (c_alpha s_beta, -s_alpha, c_alpha c_beta). See docs/model.md.

    ## Action Space
    `Box(-1, 1, (4,), float32)`, mapped by `uav_payload_env.actuators.action_to_input` (its
    inverse `input_to_action` turns a physical command into an action). Values outside [-1, 1] are
    clipped; NaN, inf and complex numbers raise ValueError.

    | index | input | physical range (default limits) |
    |---|---|---|
    | 0 | collective thrust U1 along body k | -1 -> U1 = -0.5 N (idle), +1 -> U1 = -48 N; hover (-23.5 N) is a = -0.030 |
    | 1 | U2, generalized force on phi | +-2 N m |
    | 2 | U3, generalized force on theta | +-2 N m |
    | 3 | U4, generalized force on psi | +-0.5 N m |

    With `action_mode="rates"` the action commands collective thrust and body rates instead, and a
    rate loop at every RK5 step (`actuators.RateLoop`: tau = J k_p (omega_cmd - omega), (U2, U3, U4)
    = W^T tau, each clipped to the torque limits; k_p = 20 1/s by default, a first-order lag of
    50 ms) turns them into the inputs above; `info["input"]` holds those of the last RK5 step.

    | index | command (rates mode) | physical range (default `rate_loop`) |
    |---|---|---|
    | 0 | collective thrust T = T_hover (1 + a_1), T_hover = (m + m_p) g nominal | 0.5 N (idle) to 47.1 N; hover is a = 0 |
    | 1 | body roll rate omega_x | +-4 rad/s |
    | 2 | body pitch rate omega_y | +-4 rad/s |
    | 3 | body yaw rate omega_z | +-2 rad/s |

    With `action_mode="attitude"` it commands thrust as above, roll and pitch angles (a_2, a_3) 50
    deg and the yaw rate a_4 2 rad/s: an outer loop (k_a = 5 1/s) turns the angle errors into rate
    commands for the same rate loop, so the tilt stays at the commanded at most, short of the 60 deg
    termination (`actuators.RateLoop`).

    ## Observation Space
    `Box(-100, 100, (36,), float32)`: tracking errors, attitude, swing, reference acceleration, raw
    position and velocity, the last applied action, the reference 0.5 s and 1 s ahead relative to
    the position, and the mission progress t / duration, each divided by a fixed scale and clipped
    to +-100 (never reached before a termination, except a position beyond 1 km); the table is
    in `uav_payload_env.observation` and `observation_to_state` inverts it.

    ## Rewards
    r = r_tracking + r_swing + r_effort + r_termination, each in `info["reward_terms"]`:
    r_tracking = -w_t ||r_d - r|| (so that ctrl_dt * sum r_tracking = -IAE by the rectangle rule),
    r_swing = -w_s (alpha^2 + beta^2), r_effort = -w_e ||a - a_hover||^2, r_termination = -w_T on a
    termination. Defaults w_t = 1 /m, w_s = 0.5 /rad^2, w_e = 0.01, w_T = 100. With
    `reward="bounded"` the tracking term is positive and bounded, r_tracking = 1 - tanh(||r_d - r||
    / 0.5 m), with w_s = 0.1, w_e = 0.1 and no termination penalty (a termination just ends the
    rewards): each step's reward lies in [-0.75, 1] (`RewardWeights.bounded`), the form under which
    PPO learns to fly from scratch (docs/training.md). `reward_weights` overrides either.

    ## Starting State
    At rest at the reference's start position, level, payload hanging, plus uniform noise of
    +-`initial_noise` (m, rad, m/s, rad/s scaled: position 1x, angles 0.2x, rates 0.2x) if set;
    `options["initial_state"]` overrides it.

    ## Success
    The info of the step that ends an episode (with `TrackingMetrics`, the vector env's final info,
    the SB3 adapter) holds `is_success`: 1.0 when the mission was flown to its end with a mean
    position error `iae_mission / duration` of at most 0.25 m (`metrics.SUCCESS_MEAN_ERROR`), so
    SB3's Monitor and EvalCallback report success rates.

    ## Episode End
    Terminated (with `info["termination_reason"]`, a `TerminationReason`): |phi| or |theta| >
    `max_tilt`; |alpha| or |beta| > `max_swing` (default 75 deg, before M(q) becomes
    ill-conditioned at 90 deg); ||r_d - r|| > `max_position_error`; a non-finite state or one
    with an entry beyond 1e6 (`uav_payload_env.bounds`: a diverging integration). The tilt, swing
    and finiteness bounds are checked at every RK5 substep: the integration stops before the
    first substep state that breaks one, and the episode ends on the last state within all of
    them (so no state past 90 deg is ever integrated from, and every output stays finite). The
    position error is checked at the control instants. Truncated at the end of the mission:
    `gym.make` wraps the env in a `TimeLimit` of round(mission duration / ctrl_dt) steps for the
    `ctrl_dt` it is given and the episode's trajectory (`uav_payload_env.registration.MissionTimeLimit`,
    so a trajectory given to `reset(options=...)` sets its own limit); a `max_episode_steps` passed
    to `gym.make` shortens that further.

    ## Arguments
    ```python
    env = gym.make("UAVPayload-v0", ctrl_dt=0.01, sim_dt=0.002, wind="paper", trajectory="paper",
                   params=None, randomize=None, initial_noise=0.0, action_mode="inputs",
                   reward="tracking", render_mode=None)
    ```
    `action_mode`: "inputs" (the paper's U1-U4, above), "rates" (thrust and body rates),
    "attitude" (thrust, roll, pitch, yaw rate), or an `actuators.RateLoop` or a dict of its fields
    (the rates mode with that loop); `reward`: "tracking" or "bounded" (Rewards).
    `wind`: preset name, dict or WindModel (`uav_payload_env.wind.make_wind`); `trajectory`: name,
    dict or Trajectory (`uav_payload_env.trajectories.make_trajectory`); `params`: UAVParams or a
    dict of overrides; `randomize`: True, a dict of ranges or a DomainRandomization. The time limit
    follows `ctrl_dt` (Episode End), and so does `metadata["render_fps"]` = 1 / ctrl_dt: one frame
    per step, so a recorded video plays in simulated time.

    `reset(options=...)` accepts `initial_state` (16,), `wind`, `params` and `trajectory` for that
    episode (validated; unknown keys raise ValueError).

    Inputs are bounded so that no NaN or inf can reach an observation, reward, `info` entry or
    episode metric (`uav_payload_env.bounds`, a ValueError naming the argument and the bound
    otherwise): state entries within 1e6 (m, rad, m/s, rad/s), reference positions within 1e6 m,
    wind speeds up to 150 m/s, drag coefficients up to 100 kg/m, rods up to 100 m.

    Attributes for plots and observer-based baselines: `state` (16,) float64, `time` [s],
    `reference` (3, 3), `disturbance` (6,) [N] (drag at the last sample), `wind_velocity` (2, 3),
    `params` (this episode's), `last_input` (4,) [N, N m], `mission_duration` [s] (this
    episode's trajectory); the same values are in `info`, with
    `termination_reason` (a `TerminationReason`), `termination_code` (its index in
    `kernels.env_step.REASON_CODES`, as in the vector env), `position_error` [m] and `reward_terms`.

    ## Version History
    * v0: initial release; the `action_mode` and `reward` arguments and
      `info["is_success"]` added later, with the defaults unchanged.
    """

    # render_fps is 1 / ctrl_dt per instance (one frame per step); 100 is the default ctrl_dt's.
    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 100}

    def __init__(
        self,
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
        action_mode: str | RateLoop | Mapping = "inputs",
        reward: str = "tracking",
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.config = EnvConfig.build(
            trajectory=trajectory,
            wind=wind,
            params=params,
            ctrl_dt=ctrl_dt,
            sim_dt=sim_dt,
            randomize=randomize,
            initial_noise=initial_noise,
            limits=limits,
            reward_weights=reward_weights,
            max_tilt=max_tilt,
            max_swing=max_swing,
            max_position_error=max_position_error,
            action_mode=action_mode,
            reward=reward,
        )
        self.metadata = dict(self.metadata, render_fps=1.0 / self.ctrl_dt)
        self.render_mode = render_mode
        self.action_space = action_space()
        self.observation_space = observation_space()
        self._renderer = None
        self._trail: list[np.ndarray] = []
        self._episode_wind = self.wind_model
        self._episode_trajectory = self.trajectory
        self.mission_duration = float(self.trajectory.duration)
        self.params = self.nominal_params
        self.state = np.zeros(16)
        self.time = 0.0
        self.reference = np.zeros((3, 3))
        self.disturbance = np.zeros(6)
        self.wind_velocity = np.zeros((2, 3))
        self.last_action = self.hover_action.copy()
        self.last_input = self._hover_input()
        self._sim_step = 0
        self._needs_reset = True
        self._winds = np.zeros((self.n_substeps, 2, 3))
        self._wind_cache = None
        self._ctrl_step = 0
        self._ref_grid = self.config.nominal_grid
        self._preview_steps = np.array(self.config.preview_steps, dtype=np.int64)
        self._max_preview = int(self._preview_steps.max())
        self._work = np.empty(WORK_SHAPE)
        self._x_next = np.empty(16)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode = sample_episode(self.config, self.np_random, options, self.wind_model)
        self._start_episode(*episode)
        self._trail = [self.state[:3].copy()]
        return self._observation(), self._info(TerminationReason.NONE, None)

    def _start_episode(self, params: UAVParams, trajectory, wind, x0: np.ndarray) -> None:
        self.params = params
        self._params_array = params.as_array()
        self._episode_trajectory = trajectory
        self.mission_duration = float(trajectory.duration)
        self._episode_wind = wind
        self._wind_cache = None
        self._sim_step = 0
        self._ctrl_step = 0
        self.time = 0.0
        # The reference on the control grid t_k = k ctrl_dt, evaluated once per episode.
        self._ref_grid = (
            self.config.nominal_grid if trajectory is self.trajectory else reference_grid(trajectory, self.ctrl_dt)
        )
        self.reference = self._reference_at(0)
        self.state = x0
        self.wind_velocity = self._wind_at(0, x0)
        if getattr(wind, "time_invariant", False):
            self._wind_cache = self.wind_velocity
        self.disturbance = disturbance_forces(x0[:8], x0[8:], self.wind_velocity[0], self.wind_velocity[1], params)
        self.last_action = self.hover_action.copy()
        self.last_input = self._hover_input()
        self._needs_reset = False

    def _hover_input(self) -> np.ndarray:
        """The input of the hover action: the nominal hover thrust in the rates mode (its loop
        computes the torques from the state), the mapped hover action otherwise."""
        if self.action_mode != "inputs":
            return np.array([self.nominal_params.hover_thrust, 0.0, 0.0, 0.0])
        return action_to_input(self.hover_action, self.limits)

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("call reset() before step(), and again after an episode ends")
        raw = as_real_array(action, "action")
        if raw.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {raw.shape}")
        a, u = np.empty(4), np.empty(4)
        if not action_to_input_into(raw, self.config.limits_array, a, u):  # clip to [-1, 1], then scale
            raise ValueError(f"action must be finite, got {action!r}")
        winds = self._winds
        winds[0] = self.wind_velocity
        for j in range(1, self.n_substeps):  # uniform fields: the start-of-period positions suffice
            winds[j] = self._wind_at(self._sim_step + j, self.state)
        if self.action_mode != "inputs":  # the rate loop sets u at every RK5 step (u: the last one's)
            status = integrate_rates(
                self.state,
                a,
                self.config.rate_loop_array,
                self.config.limits_array,
                winds,
                self._params_array,
                self.sim_dt,
                self.n_substeps,
                self._work,
                self._x_next,
                self.max_tilt,
                self.max_swing,
                u,
            )
        else:
            status = step_single(
                self.state,
                u,
                winds,
                self._params_array,
                self.sim_dt,
                self.n_substeps,
                self._work,
                self._x_next,
                self.max_tilt,
                self.max_swing,
            )
        self._sim_step += self.n_substeps
        self._ctrl_step += 1
        x = self._x_next.copy()
        self.state = x
        self.time = self._ctrl_step * self.ctrl_dt
        self.last_action = a
        self.last_input = u
        self.reference = self._reference_at(self._ctrl_step)
        self.wind_velocity = self._wind_at(self._sim_step, x)
        obs = np.empty(OBS_DIM, dtype=np.float32)
        self.disturbance = np.empty(6)
        terms = np.empty(4)
        code, error = post_step_into(
            x,
            self.reference,
            a,
            self.hover_action,
            self.wind_velocity,
            self._params_array,
            self.config.weights_array,
            self.config.bounds_array,
            status,
            OBS_SCALE_ARRAY,
            obs,
            self.disturbance,
            terms,
        )
        progress = self.time / self._episode_trajectory.duration
        if self._ctrl_step + self._max_preview < len(self._ref_grid):  # the common case, compiled
            preview_into(obs, x, self._ref_grid, self._ctrl_step, self._preview_steps, progress)
        else:
            fill_preview(obs, x[:3], self._preview(self._ctrl_step), progress)
        reason = _REASONS[code]
        terminated = code != 0
        self._needs_reset = terminated
        reward_terms = dict(zip(REWARD_TERMS, terms.tolist(), strict=True))
        if self.render_mode is not None:
            self._trail.append(x[:3].copy())
            self._trail = self._trail[-200:]
        if self.render_mode == "human":
            self.render()
        return obs, float(terms.sum()), terminated, False, self._info(reason, reward_terms, error)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self.render_mode)
        return self._renderer.draw(
            self.state,
            self.params.l,
            self.reference[0],
            self.wind_velocity[0],
            self.time,
            trail=np.array(self._trail),
            info_text=f"|d_v| = {np.linalg.norm(self.disturbance[:3]):.2f} N",
        )

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ helpers
    def _preview(self, k: int) -> np.ndarray:
        """r_d at the PREVIEW_TIMES after step k, (2, 3) [m]."""
        return np.stack([self._reference_at(k + p)[0] for p in self.config.preview_steps])

    def _reference_at(self, k: int) -> np.ndarray:
        if k < len(self._ref_grid):
            return self._ref_grid[k]
        return self._episode_trajectory.evaluate(k * self.ctrl_dt)

    def _wind_at(self, sim_step: int, x: np.ndarray) -> np.ndarray:
        """Wind at the UAV and the payload (2, 3) at t = sim_step * sim_dt (sampled once per step)."""
        if self._wind_cache is not None:
            return self._wind_cache
        points = np.stack([x[:3], payload_position(x[:8], self.params)])
        return np.asarray(self._episode_wind.sample(sim_step * self.sim_dt, points), dtype=np.float64)

    def _observation(self) -> np.ndarray:
        return build_observation(
            self.state,
            self.reference,
            self.last_action,
            self._preview(self._ctrl_step),
            self.time / self._episode_trajectory.duration,
        )

    def _info(self, reason: TerminationReason, terms: dict | None, error: float | None = None) -> dict:
        if error is None:
            error = float(np.linalg.norm(self.reference[0] - self.state[:3]))
        return {
            "time": self.time,
            "state": self.state.copy(),
            "reference": self.reference.copy(),
            "disturbance": self.disturbance.copy(),
            "wind": self.wind_velocity.copy(),
            "input": self.last_input.copy(),
            "position_error": error,
            "termination_reason": reason,
            "termination_code": _REASONS.index(reason),
            "reward_terms": terms if terms is not None else dict.fromkeys(REWARD_TERMS, 0.0),
        }
