"""A native vectorized environment: N copies of `UAVPayloadEnv` stepped in one compiled call.

    envs = gym.make_vec("UAVPayload-v0", num_envs=1024, vectorization_mode="vector_entry_point")

Environment i behaves exactly as a `UAVPayloadEnv` reset with seed `seed + i` (the same random
draws in the same order: domain randomization, initial noise, wind), so a vector env and N single
envs with the same seeds give the same trajectories (tests/test_vector_env.py). The class
docstring gives the step's two paths, the threads, the autoreset modes and the infos.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numba
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .actuators import action_to_input
from .config import ConfigAttributes, EnvConfig, reference_grid
from .dynamics import payload_position
from .env import (
    OBS_SCALE_ARRAY,
    TerminationReason,
    action_space,
    as_real_array,
    observation_space,
    sample_episode,
)
from .kernels.dynamics import step_batch
from .kernels.env_step import REASON_CODES, REWARD_TERMS, post_step_batch
from .kernels.rate_loop import step_batch_rates
from .kernels.vector_step import StepSettings, VectorState, vector_step_batch
from .metrics import EPISODE_METRIC_KEYS, EpisodeRecorder
from .observation import OBS_DIM, build_observation, fill_preview
from .registration import mission_steps
from .thread_choice import FixedThreads, ThreadChooser
from .wind.batched import BatchedWindSampler
from .wind.drag import disturbance_forces
from .wind.fused import FusedWindArrays, empty_wind_arrays

__all__ = ["AUTO_THREADS_MIN_ENVS", "REASON_CODES", "UAVPayloadVectorEnv", "select_num_threads"]

# Old name of metrics.EPISODE_METRIC_KEYS, kept while agents/vec_env.py imports it from here.
EPISODE_KEYS = EPISODE_METRIC_KEYS
_REASON_ARRAY = np.array([TerminationReason[name] for name in REASON_CODES], dtype=object)
# Their messages, by code: `infos["termination_message"]` indexes this (str() of 1,024 enum
# members took 3.4 ms per step with an episode end at N = 1024), at the width of the longest
# message among the step's codes (as str() of each row's reason gave it).
_REASON_TEXT = np.array([str(reason) for reason in _REASON_ARRAY])
_REASON_TEXT_LENGTH = np.array([len(str(reason)) for reason in _REASON_ARRAY])

# "auto" runs one thread below this many environments and all of numba's threads from it on
# (measurements in select_num_threads).
AUTO_THREADS_MIN_ENVS = 65_536


@numba.njit(cache=True, nogil=True)
def _none_pending_within(autoreset, ctrl_step, n_steps, limit):
    """not autoreset.any() and ctrl_step.max() + n_steps < limit, in one compiled pass (a loop:
    numba compiles no generator in all())."""
    for i in range(ctrl_step.shape[0]):  # noqa: SIM110
        if autoreset[i] or ctrl_step[i] + n_steps >= limit:
            return False
    return True


def _rows_only(infos: dict, rows: np.ndarray) -> dict:
    """A copy of vector infos that holds only `rows` (as gymnasium's sync env builds final_info):
    each mask and'ed with rows, the other rows' values zero (None in object arrays, "" in strings),
    final_obs and its mask left out."""
    out = {}
    for key, value in infos.items():
        if key in ("final_obs", "_final_obs"):
            continue
        if isinstance(value, dict):
            out[key] = _rows_only(value, rows)
        elif key.startswith("_"):
            out[key] = value & rows
        else:
            kept = value.copy()
            kept[~rows] = None if kept.dtype == object else "" if kept.dtype.kind == "U" else 0
            out[key] = kept
    return out


@numba.njit(cache=True, nogil=True)
def _all_finite(a):
    """np.all(np.isfinite(a)) for a float64 array (a loop: numba compiles no generator in all())."""
    for v in a.flat:  # noqa: SIM110
        if not np.isfinite(v):
            return False
    return True


def select_num_threads(num_envs: int, num_threads: int | str = "auto") -> int:
    """Numba threads for stepping `num_envs` environments.

    "auto" gives 1 below `AUTO_THREADS_MIN_ENVS` environments and `numba.config.NUMBA_NUM_THREADS`
    (all cores, or the NUMBA_NUM_THREADS environment variable) from it on; an integer is used as
    given. The choice depends on nothing else, so it is the same on every call.

    Why one thread below 65,536 environments: waking threads for every step of a small batch costs
    more than the batch, and much more when the cores are busy with other work. Native vector env
    steps per second (`UAVPayload-v0`, hover actions, median of 3 runs of 1.5 s, one thread
    against two, on the 2-core development host while four other jobs ran on it, load average
    3-5), from `python -m uav_payload_env.thread_rates` (and `--sizes 32768` for the last column):

    | N | 1 | 2 | 4 | 8 | 16 | 64 | 256 | 1024 | 4096 | 8192 | 16384 | 32768 |
    |---|---|---|---|---|---|---|---|---|---|---|---|---|
    | 1 thread | 6,662 | 12,318 | 26,005 | 43,555 | 70,852 | 132,589 | 172,971 | 189,932 | 147,627 | 188,202 | 131,880 | 130,578 |
    | 2 threads | 6,485 | 251 | 536 | 1,086 | 2,150 | 8,256 | 32,694 | 122,778 | 145,496 | 117,214 | 125,152 | 126,576 |

    Two threads won at no size there; the gap closes with N (2 threads at 4 % of 1 thread for
    N = 2, 97 % at 32,768), so "auto" switches to all threads only above the largest size
    measured. On an idle machine threads pay off at much smaller N (1.9x at N = 1024 on the same
    host idle): the vector env's default, num_threads="adaptive", measures instead.

    Raises:
        ValueError: if num_threads is not "auto" or an integer in [1, NUMBA_NUM_THREADS].
    """
    available = numba.config.NUMBA_NUM_THREADS
    if num_threads == "auto":
        return 1 if num_envs < AUTO_THREADS_MIN_ENVS else available
    if (
        isinstance(num_threads, bool)
        or not isinstance(num_threads, (int, np.integer))
        or not 1 <= num_threads <= available
    ):
        raise ValueError(
            f"num_threads must be 'auto' or an integer in [1, {available}] (NUMBA_NUM_THREADS), got {num_threads!r}"
        )
    return int(num_threads)


class UAVPayloadVectorEnv(ConfigAttributes, VectorEnv):
    """N `UAVPayloadEnv` in lockstep; arguments as `UAVPayloadEnv`, plus:

    Args:
        num_envs: N.
        max_episode_steps: "mission" (default): truncation after round(mission duration /
            ctrl_dt) steps of each episode's trajectory (the constructor's, or one given to
            `reset(options=...)`), the limit `gym.make` applies to the single env; an integer:
            after that many steps or at the end of the mission, whichever comes first (as
            `gym.make(..., max_episode_steps=...)`); None: as "mission" (None is what
            gymnasium's `make` and `make_vec` take for the registered limit, so every mode reads
            it the same); "never": never truncate.
        autoreset_mode: "next_step" (default) or "same_step".
        num_threads: numba threads stepping the environments: "adaptive" (default: measured, see
            Threads below), "auto" (`select_num_threads`) or an integer in
            [1, NUMBA_NUM_THREADS]; the episodes do not depend on it. Also through
            `gym.make_vec(..., vectorization_mode="vector_entry_point", num_threads=...)`.

    Stepping: in the common case (every environment on the shared reference grid with the preview
    inside it, none held by `step(..., active=...)`) the whole step is one compiled call
    (`kernels.vector_step.vector_step_batch`) on this env's arrays (`kernel_arrays()`,
    `kernel_settings()`): the wind (held for the time-invariant ones; gusts, Dryden turbulence and
    their sums with a steady wind sampled inside the call, `wind.fused`; another structure sampled
    for all its rows just before, `wind.batched`), the RK5 plant, reference and preview,
    observation, drag, termination, reward terms, the episode-metric sample and the info arrays.
    The environments that reset in the step are skipped by the call and reset after it. Other
    steps take the general path: `kernels.dynamics.step_batch` and `kernels.env_step.post_step_batch`
    with NumPy around them (any trajectory, any wind model). Both paths give the same bits
    (tests/test_vector_env.py).

    Threads: the kernels split the environments over numba threads. "adaptive" times the compiled
    calls and runs them on one thread or on all of numba's, whichever has been faster under the
    machine's current load (`thread_choice.ThreadChooser`, probing the other count now and then);
    "auto" chooses by the batch size alone (`select_num_threads`); an integer fixes the count.
    Each environment is integrated by one thread alone, so the episodes are the same bits.

    Autoreset: gymnasium's default NEXT_STEP mode (the step after an episode ended resets that
    environment, ignoring its action, and returns reward 0), or SAME_STEP (reset at once; the last
    observation and info of the ended episode are in `infos["final_obs"]` and `infos["final_info"]`).

    Infos: arrays over the environments, with the `_key` masks of gymnasium's vector convention:
    `time`, `state`, `reference`, `disturbance`, `wind`, `input`, `position_error`,
    `termination_reason` (object array of `TerminationReason`), `termination_code` (index into
    `REASON_CODES`), `reward_terms` (a dict of (N,) arrays by `REWARD_TERMS`, with their masks),
    and in the step that ends an episode (in SAME_STEP mode: in `final_info`) the episode metrics
    of `TrackingMetrics` (`iae`, `ise`, `itae`, `rmse`, `max_error`, `max_swing_deg`,
    `control_effort`, `episode_time`, `failed`, `iae_mission`) and `termination_message`. These
    are the keys and shapes of `gym.make_vec(..., vectorization_mode="sync")` (with
    `wrappers=[TrackingMetrics]`), but: `final_obs` is an (N, 36) float32 array, zero in the rows whose `_final_obs` is False
    (sync: an object array with None there); `termination_message` is a string array (sync: an
    object array of strings); after `reset(options={"reset_mask": ...})` the rows not reset hold
    their current values (sync: zeros).

    Rendering: `render_mode="rgb_array"` makes `render()` return a tuple of N frames (as
    gymnasium's sync vector env), at `metadata["render_fps"]` = 1 / ctrl_dt.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | str | None = "mission",
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        num_threads: int | str = "adaptive",
        **env_kwargs,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if max_episode_steps not in (None, "mission", "never") and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, (int, np.integer))
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be a positive integer, 'mission', None (the mission) or 'never', got "
                f"{max_episode_steps!r}"
            )
        render_mode = env_kwargs.pop("render_mode", None)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        names = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}
        if isinstance(autoreset_mode, str) and autoreset_mode.lower() in names:
            autoreset_mode = names[autoreset_mode.lower()]
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be next_step or same_step, got {autoreset_mode!r}") from None
        if self.autoreset_mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode must be next_step or same_step, got {autoreset_mode!r}")
        self.config = EnvConfig.build(**env_kwargs)  # validates every argument
        self.metadata = dict(self.metadata, autoreset_mode=self.autoreset_mode, render_fps=1.0 / self.ctrl_dt)
        self.num_envs = int(num_envs)
        self.num_threads = num_threads  # validated; see the property
        # The cap on every episode (None: the mission's end alone), or no truncation at all.
        self._never_truncate = isinstance(max_episode_steps, str) and max_episode_steps == "never"
        self._step_cap = None if max_episode_steps in (None, "mission", "never") else int(max_episode_steps)
        # The limit of an episode of the constructor's trajectory (the rows on the shared grid).
        self.max_episode_steps = None if self._never_truncate else self._episode_limit(self.trajectory)
        self._renderer = None
        self.single_observation_space = observation_space()
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n = self.num_envs
        self._wind_models = [copy.deepcopy(self.wind_model) for _ in range(n)]
        self._episode_winds = list(self._wind_models)
        self._wind_sampler = BatchedWindSampler(self._wind_models)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self.params = [self.nominal_params] * n
        self._P = np.tile(self.nominal_params.as_array(), (n, 1))
        self.states = np.zeros((n, 16))
        self.last_actions = np.tile(self.hover_action, (n, 1))
        # every reset's last input: the mapped hover action, or the rate loop's hover thrust
        self._hover_input = (
            np.array([self.nominal_params.hover_thrust, 0.0, 0.0, 0.0])
            if self.action_mode != "inputs"
            else action_to_input(self.hover_action, self.limits)
        )
        self.last_inputs = np.tile(self._hover_input, (n, 1))
        self.references = np.zeros((n, 3, 3))
        self.winds = np.zeros((n, 2, 3))
        self.disturbances = np.zeros((n, 6))
        self._invariant = np.zeros(n, dtype=bool)
        # The time-varying rows whose wind the compiled steps sample (`wind.fused`).
        self._fused = np.zeros(n, dtype=bool)
        self._no_wind_arrays = empty_wind_arrays(n)
        self._ctrl_step = np.zeros(n, dtype=np.int64)
        self._sim_step = np.zeros(n, dtype=np.int64)
        self._grids: list[np.ndarray] = [np.zeros((0, 3, 3))] * n
        self._trajectories = [self.trajectory] * n
        # The reference on the control grid t_k = k ctrl_dt, shared by the envs on the default trajectory.
        self._shared_grid = np.ascontiguousarray(self.config.nominal_grid, dtype=np.float64)
        self._preview_steps = np.array(self.config.preview_steps, dtype=np.int64)
        self._max_preview = int(self._preview_steps.max())
        self._durations = np.full(n, self.trajectory.duration)
        self._row_limits = np.full(n, self.max_episode_steps or 0, dtype=np.int64)  # 0: none
        self._on_shared_grid = np.ones(n, dtype=bool)
        self._autoreset = np.zeros(n, dtype=bool)
        self._started = np.zeros(n, dtype=bool)  # reset at least once (step() refuses before)
        self._all_started = False
        self._no_reasons = None  # `_infos_from`: the all-NONE reasons array, built once
        self._row_sets: dict | None = None  # `_rows`: what the resets decide, computed once per reset
        self._recorder = EpisodeRecorder(n)
        self._limits_array = self.limits.as_array()
        self._W = np.zeros((n, self.n_substeps, 2, 3))
        self._X_next = np.zeros((n, 16))
        self._status = np.zeros(n, dtype=np.int8)
        self._reasons = np.zeros(n, dtype=np.int64)
        self._errors = np.zeros(n)
        self._kernel_arrays = VectorState(
            states=self.states,
            inputs=self.last_inputs,
            actions=self.last_actions,
            substep_winds=self._W,
            winds=self.winds,
            invariant=self._invariant,
            fused=self._fused,
            params=self._P,
            ctrl_step=self._ctrl_step,
            sim_step=self._sim_step,
            durations=self._durations,
            references=self.references,
            disturbances=self.disturbances,
            reasons=self._reasons,
            errors=self._errors,
            status=self._status,
        )
        self._kernel_settings: StepSettings | None = None
        # What the compiled step is handed: plain tuples (`uav_payload_env.kernels`).
        self._kernel_members = (tuple(self._kernel_arrays), tuple(self._recorder.kernel_arrays()))

    def kernel_arrays(self) -> VectorState:
        """The per-environment arrays a compiled step reads and advances in place
        (`kernels.vector_step`, `agents.held_step`)."""
        return self._kernel_arrays

    def kernel_settings(self) -> StepSettings:
        """What every environment of a compiled step shares: the limits, steps, bounds, reward
        weights, reference grid and time limit of this env."""
        max_steps = 0 if self.max_episode_steps is None else int(self.max_episode_steps)
        if self._kernel_settings is None or self._kernel_settings.max_steps != max_steps:
            self._kernel_settings = StepSettings(
                limits=self._limits_array,
                sim_dt=self.sim_dt,
                n_substeps=self.n_substeps,
                max_tilt=self.max_tilt,
                max_swing=self.max_swing,
                grid=self._shared_grid,
                preview_steps=self._preview_steps,
                ctrl_dt=self.ctrl_dt,
                hover_action=self.hover_action,
                weights=self.config.weights_array,
                bounds=self.config.bounds_array,
                obs_scale=OBS_SCALE_ARRAY,
                max_steps=max_steps,
                rate_loop=self.config.rate_loop_array,
            )
        return self._kernel_settings

    @property
    def episode_recorder(self) -> EpisodeRecorder:
        """The streaming episode metrics of the environments (one record per row)."""
        return self._recorder

    @property
    def num_threads(self) -> int:
        """The numba thread count the steps run on now (with "adaptive": the one chosen so far).

        Assign "adaptive", "auto" or a count to change the setting (as the constructor's argument)."""
        return self._threads.current

    @num_threads.setter
    def num_threads(self, value: int | str) -> None:
        if isinstance(value, str) and value == "adaptive":
            mode = value
        else:
            try:
                mode = select_num_threads(self.num_envs, value)
            except ValueError:
                raise ValueError(
                    f"num_threads must be 'adaptive', 'auto' or an integer in [1, {numba.config.NUMBA_NUM_THREADS}] "
                    f"(NUMBA_NUM_THREADS), got {value!r}"
                ) from None
        self._thread_mode = mode
        # One chooser per path: a general-path step (resets, other trajectories) costs more than a
        # common one, and the chooser compares calls of one kind.
        self._threads = self.thread_choice()
        self._threads_general = self.thread_choice()

    @property
    def thread_switches(self) -> int:
        """How often "adaptive" has changed the thread count of the common step (0 for a fixed count)."""
        return self._threads.switches

    @property
    def thread_mode(self) -> int | str:
        """The `num_threads` setting: "adaptive" or the fixed count it resolved to."""
        return self._thread_mode

    def thread_choice(self) -> ThreadChooser | FixedThreads:
        """A new chooser of thread counts by this env's `num_threads` setting, for a caller that runs
        its own compiled calls over these environments (`agents.held_step`): its `timed()` block
        runs on the chosen count and restores the caller's. "adaptive" chooses between one thread
        and the caller's numba thread count when the env was set up (numba.get_num_threads(): all
        cores unless the process lowered it)."""
        if self._thread_mode == "adaptive":
            return ThreadChooser(1 if self.num_envs == 1 else numba.get_num_threads())
        return FixedThreads(self._thread_mode)

    # ------------------------------------------------------------------ per-environment reset
    def _episode_limit(self, trajectory) -> int:
        """The time limit of an episode flying `trajectory` [control steps]: its mission's end,
        or the integer `max_episode_steps` if that comes first."""
        limit = mission_steps(trajectory.duration, self.ctrl_dt)
        return limit if self._step_cap is None else min(limit, self._step_cap)

    def _reset_one(self, i: int, seed: int | None, options: dict | None) -> None:
        self._row_sets = None  # (again at the end: a reset that raises part-way leaves it cleared)
        if seed is not None or self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(seed)
        params, trajectory, wind, x0 = sample_episode(self.config, self._rngs[i], options, self._wind_models[i])
        self.params[i] = params
        self._P[i] = params.as_array()
        self._trajectories[i] = trajectory
        self._episode_winds[i] = wind
        grid = self._shared_grid if trajectory is self.trajectory else reference_grid(trajectory, self.ctrl_dt)
        self._grids[i] = grid
        self._on_shared_grid[i] = trajectory is self.trajectory
        self._durations[i] = trajectory.duration
        self._row_limits[i] = 0 if self._never_truncate else self._episode_limit(trajectory)
        self._ctrl_step[i] = 0
        self._sim_step[i] = 0
        self.states[i] = x0
        self.references[i] = grid[0]
        self.winds[i] = self._sample(i, 0, x0)
        self._invariant[i] = bool(getattr(wind, "time_invariant", False))
        self._wind_sampler.refresh(i, wind)  # after step 0: the sampler continues from step 1
        self._fused[i] = (
            self._wind_sampler.fused is not None and not self._invariant[i] and self._wind_sampler.batched_rows()[i]
        )
        self._row_sets = None
        self.disturbances[i] = disturbance_forces(x0[:8], x0[8:], self.winds[i, 0], self.winds[i, 1], params)
        self.last_actions[i] = self.hover_action
        self.last_inputs[i] = self._hover_input

    def _rows(self) -> dict:
        """What changes only at resets, for the step: "python_wind" (the time-varying rows sampled
        in Python), "fused" (those sampled in the compiled steps), "shared" (whether every
        environment is on the shared reference grid) and "batched" (whether every time-varying
        wind is in the batched sampler)."""
        if self._row_sets is None:
            self._row_sets = {
                "python_wind": np.flatnonzero(~self._invariant & ~self._fused),
                "fused": np.flatnonzero(self._fused),
                "shared": bool(self._on_shared_grid.all()),
                "batched": bool(self._wind_sampler.batched_rows()[~self._invariant].all()),
            }
        return self._row_sets

    def _points(self, i: int) -> np.ndarray:
        x = self.states[i]
        return np.stack([x[:3], payload_position(x[:8], self.params[i])])

    def _sample(self, i: int, sim_step: int, x: np.ndarray) -> np.ndarray:
        points = np.stack([x[:3], payload_position(x[:8], self.params[i])])
        return np.asarray(self._episode_winds[i].sample(sim_step * self.sim_dt, points), dtype=np.float64)

    def _observe(self, rows: np.ndarray, obs: np.ndarray) -> None:
        """Preview entries of the observations of `rows` (obs rows already hold the core entries)."""
        rows = np.asarray(rows, dtype=np.int64)
        if rows.size == 0:
            return
        k = self._ctrl_step[rows]
        preview = np.empty((rows.size, len(self.config.preview_steps), 3))
        grid = self._shared_grid
        shared = self._on_shared_grid[rows]
        for j, p in enumerate(self.config.preview_steps):
            index = k + p
            ok = shared & (index < grid.shape[0])
            preview[ok, j] = grid[index[ok], 0]
            for r in np.flatnonzero(~ok):
                preview[r, j] = self._reference(rows[r], k[r] + p)[0]
        block = obs[rows]
        fill_preview(block, self.states[rows, :3], preview, k * self.ctrl_dt / self._durations[rows])
        obs[rows] = block

    def _reference(self, i: int, k: int) -> np.ndarray:
        grid = self._grids[i]
        return grid[k] if k < grid.shape[0] else self._trajectories[i].evaluate(k * self.ctrl_dt)

    def _seeds(self, seed) -> list:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        try:
            seeds = list(seed)
        except TypeError:
            raise ValueError(f"seed must be an int, {self.num_envs} ints or None, got {seed!r}") from None
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be an int or {self.num_envs} seeds, got {len(seeds)}")
        bad = [s for s in seeds if s is not None and (isinstance(s, bool) or not isinstance(s, (int, np.integer)))]
        if bad:
            raise ValueError(f"seeds must be ints or None, got {bad[:4]!r}")
        return seeds

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict | None = None):
        """Reset all environments (or those in `options["reset_mask"]`)."""
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must have shape ({self.num_envs},), got {mask.shape}")
        seeds = self._seeds(seed)
        for i in np.flatnonzero(mask):
            self._reset_one(i, seeds[i], options or None)
        self._autoreset[mask] = False
        self._started |= mask
        self._all_started = bool(self._started.all())
        self._start_metrics(mask)
        obs = build_observation(self.states, self.references, self.last_actions)
        self._observe(np.arange(self.num_envs), obs)
        return obs, self._infos(np.zeros(self.num_envs, dtype=np.int64), None, mask)

    def _start_metrics(self, mask: np.ndarray) -> None:
        norms = np.linalg.norm(self.references[:, 0] - self.states[:, :3], axis=1)
        self._recorder.start(mask, self._ctrl_step * self.ctrl_dt, norms, self._swings())

    def _swings(self) -> np.ndarray:
        """max(|alpha|, |beta|) of each environment (N,) [rad]."""
        return np.max(np.abs(self.states[:, 6:8]), axis=1)

    def step(self, actions, active: np.ndarray | None = None):
        """Advance every environment one control step (gymnasium's `VectorEnv.step`).

        `active` (N,) booleans, an extension for agents that act at a lower rate
        (`agents.vec_env.SB3VectorEnv` with action_repeat): the rows outside it are held, not
        advanced: reward 0, neither terminated nor truncated, their observation and state as they
        were (their actions are ignored but must still be finite).
        """
        if not self._all_started and not self._started.all():
            never = np.flatnonzero(~self._started).tolist()
            raise RuntimeError(f"call reset() before step() (environments {never} were never reset)")
        actions = as_real_array(actions, "actions")
        if actions.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {actions.shape}")
        if not _all_finite(actions):  # compiled: np.isfinite over (N, 4) cost 5-15 us a step
            bad = np.flatnonzero(~np.all(np.isfinite(actions), axis=1))
            raise ValueError(f"actions must be finite; rows {bad.tolist()} are not")
        resetting = self._autoreset.copy()
        any_resetting = bool(resetting.any())  # each flag's any() once: the common step is ~70 us of Python
        held = np.zeros(self.num_envs, dtype=bool)
        any_held = False
        if active is not None:
            mask = np.asarray(active)
            if mask.shape != (self.num_envs,) or mask.dtype != bool:
                raise ValueError(f"active must be booleans of shape ({self.num_envs},), got {mask.dtype} {mask.shape}")
            held = ~mask & ~resetting
            any_held = bool(held.any())
        common = not any_held and self._common_case(resetting, any_resetting)
        if common:  # the rewards, flags and info arrays filled by the compiled call
            with self._threads.timed():
                obs, terms, out = self._advance_common(np.ascontiguousarray(actions), resetting, any_resetting)
            rewards, terminated, truncated = out.pop("rewards"), out.pop("terminated"), out.pop("truncated")
            infos = self._infos_from(out, terms, None)
        else:
            active = ~resetting & ~held
            a = np.clip(actions, -1.0, 1.0)
            u = action_to_input(a, self.limits)
            effort = np.sum((a - self.hover_action) ** 2, axis=1) * self.ctrl_dt
            with self._threads_general.timed():
                obs, terms = self._advance_general(a, u, effort, active)
            reasons = np.where(active, self._reasons, 0)
            terms[resetting | held] = 0.0
            rewards = terms.sum(axis=1)  # ((t0 + t1) + t2) + t3, as the compiled call adds them
            terminated = active & (reasons != 0)
            truncated = np.zeros(self.num_envs, dtype=bool)
            if not self._never_truncate:  # each row's own limit (rows off the shared grid fly other missions)
                truncated = active & ~terminated & (self._ctrl_step >= self._row_limits)
            # The kernels' ||r_d - r|| (the bits of np.linalg.norm: the same sum in the same order).
            infos = self._infos(reasons, terms, np.ones(self.num_envs, dtype=bool), self._errors)
        done = terminated | truncated
        if done.any():
            self._episode_infos(infos, done, terminated)
        if any_held:  # their observation as it was (the post-step kernels recompute it at the same state)
            obs[held] = build_observation(self.states[held], self.references[held], self.last_actions[held])
            self._observe(np.flatnonzero(held), obs)
        # Resets: NEXT_STEP rows that ended last step, or SAME_STEP rows that end now.
        if any_resetting:
            for i in np.flatnonzero(resetting):
                self._reset_one(i, None, None)
            self._start_metrics(resetting)
            obs[resetting] = build_observation(
                self.states[resetting], self.references[resetting], self.last_actions[resetting]
            )
            self._observe(np.flatnonzero(resetting), obs)
            fresh = self._infos_arrays()
            for key in ("time", "state", "reference", "disturbance", "wind", "input", "position_error"):
                infos[key][resetting] = fresh[key][resetting]
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            if done.any():
                infos["final_obs"] = np.where(done[:, None], obs, 0.0).astype(np.float32)
                infos["_final_obs"] = done.copy()
                # The ended episodes' infos, without final_obs and its mask (as gymnasium's sync env).
                infos["final_info"] = _rows_only(infos, done)
                infos["_final_info"] = done.copy()
                for i in np.flatnonzero(done):
                    self._reset_one(i, None, None)
                self._start_metrics(done)
                obs[done] = build_observation(self.states[done], self.references[done], self.last_actions[done])
                self._observe(np.flatnonzero(done), obs)
                self._reset_rows_infos(infos, done)
            self._autoreset[:] = False
        else:
            self._autoreset = done
        return obs, rewards, terminated, truncated, infos

    def _reset_rows_infos(self, infos: dict, done: np.ndarray) -> None:
        """SAME_STEP: the top-level infos of the rows that ended and were reset describe their new
        episode, as their observation does (its reset info, as gymnasium's sync env gives); the
        ended episodes' infos, with the episode metrics, are in final_info only."""
        fresh = self._infos(np.zeros(self.num_envs, dtype=np.int64), None, np.ones(self.num_envs, dtype=bool))
        for key, value in fresh.items():
            if key == "reward_terms":
                for name in REWARD_TERMS:
                    infos[key][name][done] = value[name][done]
            elif not key.startswith("_"):
                infos[key][done] = value[done]
        for key in (*EPISODE_METRIC_KEYS, "termination_message"):  # an ended episode's only: no row has them
            infos.pop(key, None)
            infos.pop(f"_{key}", None)

    def restart_rows(self, mask: np.ndarray, obs: np.ndarray) -> None:
        """Reset the environments in `mask` as a SAME_STEP autoreset does (new episode, its metrics
        started) and write their first observations into those rows of obs (N, 36). For a caller
        that stepped the rows itself (`agents.held_step`) and ended their episodes."""
        for i in np.flatnonzero(mask):
            self._reset_one(i, None, None)
        self._start_metrics(mask)
        obs[mask] = build_observation(self.states[mask], self.references[mask], self.last_actions[mask])
        self._observe(np.flatnonzero(mask), obs)

    def episode_metrics(self, terminated: np.ndarray) -> dict:
        """The episode metrics (arrays (N,) by `metrics.EPISODE_METRIC_KEYS`) of rows whose last
        sample ends their episode, `terminated` (N,) marking the failures: `info["final_info"]`'s."""
        return self._recorder.episode(terminated, self._durations, self.max_position_error)

    def held_rows_observed(self, rows: np.ndarray) -> None:
        """What a step that holds `rows` (`step(..., active=...)`) recomputes for them at their
        unchanged state: drag, termination reason and position error (`post_step_batch`), for a
        caller that stepped the other rows itself (`agents.held_step`)."""
        rows = np.asarray(rows, dtype=np.int64)
        n = rows.size
        dist, reasons, errors = np.empty((n, 6)), np.empty(n, dtype=np.int64), np.empty(n)
        post_step_batch(
            self.states[rows],
            self.references[rows],
            self.last_actions[rows],
            self.hover_action,
            self.winds[rows],
            self._P[rows],
            self.config.weights_array,
            self.config.bounds_array,
            np.zeros(n, dtype=np.int8),
            OBS_SCALE_ARRAY,
            np.empty((n, OBS_DIM), dtype=np.float32),
            dist,
            np.empty((n, 4)),
            reasons,
            errors,
        )
        self.disturbances[rows], self._reasons[rows], self._errors[rows] = dist, reasons, errors

    def held_step_possible(self, n_steps: int) -> bool:
        """Whether the next n_steps control steps of every environment can run in one compiled call
        (`agents.held_step`): no reset pending, every environment on the shared reference grid with
        its preview inside it for those steps, and every time-varying wind in the batched sampler."""
        rows = self._rows()
        return (
            rows["shared"]
            and rows["batched"]
            and _none_pending_within(
                self._autoreset, self._ctrl_step, n_steps + self._max_preview, self._shared_grid.shape[0]
            )
        )

    def sample_wind_block(self, n_steps: int, out: np.ndarray) -> None:
        """The wind of the time-varying rows that are not fused (`fused_wind_arrays`) for the next
        n_steps simulation steps (sim_step + 1 ...) into out (N, n_steps, 3) (the other rows
        untouched), advancing their wind models."""
        rows = self._rows()["python_wind"]
        if rows.size:
            out[rows] = self._wind_sampler.sample(rows, self._sim_step[rows] + 1, n_steps, self.sim_dt, self._points)

    def _sample_time_varying(self, active: np.ndarray | None) -> np.ndarray:
        """Fill self._W for the active rows whose wind varies in time (steps s+1 .. s+n), and
        advance their self.winds to step s+n; returns those rows. active None: the rows whose
        wind the compiled step does not sample (`_rows()["python_wind"]`)."""
        rows = self._rows()["python_wind"] if active is None else np.flatnonzero(active & ~self._invariant)
        if rows.size:  # all rows at once
            block = self._wind_sampler.sample(
                rows, self._sim_step[rows] + 1, self.n_substeps, self.sim_dt, self._points
            )
            self._W[rows, 0] = self.winds[rows]
            self._W[rows, 1:] = block[:, : self.n_substeps - 1, None, :]
            self.winds[rows] = block[:, self.n_substeps - 1, None, :]
        return rows

    def fused_wind_arrays(self, n_steps: int) -> FusedWindArrays:
        """The wind arrays of the compiled steps for the next n_steps simulation steps: the rows
        of `kernel_arrays().fused` are sampled inside the compiled call, from the batch's own
        arrays (their Dryden noise drawn here first)."""
        fused = self._wind_sampler.fused
        rows = self._rows()["fused"]
        if fused is None or not rows.size:  # no row to sample (then none is marked fused)
            return self._no_wind_arrays
        fused.prepare(rows, n_steps)
        return fused.arrays()

    def _common_case(self, resetting: np.ndarray, any_resetting: bool) -> bool:
        """Whether this step can run as one `vector_step_batch` call (with no environment held):
        every one tracks the shared reference grid, and the preview of those that do not reset
        in this step (`resetting`; any_resetting: whether there is one) stays inside the grid."""
        if not self._rows()["shared"]:
            return False
        steps = self._ctrl_step[~resetting] if any_resetting else self._ctrl_step
        return steps.size == 0 or int(steps.max()) + 1 + self._max_preview < self._shared_grid.shape[0]

    def _advance_common(
        self, actions: np.ndarray, resetting: np.ndarray, any_resetting: bool
    ) -> tuple[np.ndarray, np.ndarray, dict]:
        """The step of all environments but the `resetting` ones (any_resetting: whether there
        is one) in one compiled call (`kernels.vector_step`, which also clips and maps the
        actions, samples the fused winds and fills the info arrays); returns the observations,
        the reward terms and those arrays (the rewards and flags among them)."""
        n = self.num_envs
        if any_resetting:
            self._sample_time_varying(~resetting & ~self._fused)
        else:
            self._sample_time_varying(None)
        obs, terms, effort = np.empty((n, OBS_DIM), dtype=np.float32), np.empty((n, 4)), np.empty(n)
        infos = {  # StepOutputs after obs, terms and effort
            "time": np.empty(n),
            "state": np.empty_like(self.states),
            "reference": np.empty_like(self.references),
            "disturbance": np.empty_like(self.disturbances),
            "wind": np.empty_like(self.winds),
            "input": np.empty_like(self.last_inputs),
            "position_error": np.empty(n),
            "rewards": np.empty(n),
            "termination_code": np.empty(n, dtype=np.int64),
            "terminated": np.empty(n, dtype=bool),
            "truncated": np.empty(n, dtype=bool),
        }
        out = (obs, terms, effort, *infos.values())  # the members of a StepOutputs
        settings = tuple(self.kernel_settings())
        state, recorder = self._kernel_members
        vector_step_batch(
            actions, resetting, settings, state, recorder, tuple(self.fused_wind_arrays(self.n_substeps)), out
        )
        return obs, terms, infos

    def _advance_general(
        self, a: np.ndarray, u: np.ndarray, effort: np.ndarray, active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The step of the active environments in NumPy around the compiled plant and post-step
        kernels (any wind, trajectory and reset pattern); returns the observations and the reward terms."""
        W = self._W
        W[:] = self.winds[:, None]  # time-invariant winds: the same field at every substep
        self._sample_time_varying(active)
        if self.action_mode != "inputs":  # the rate loop sets u at every RK5 step (u: the last one's)
            u = np.empty_like(u)
            step_batch_rates(
                self.states,
                np.ascontiguousarray(a),
                self.config.rate_loop_array,
                self._limits_array,
                W,
                self._P,
                self.sim_dt,
                self.n_substeps,
                self._X_next,
                self._status,
                self.max_tilt,
                self.max_swing,
                u,
            )
        else:
            step_batch(
                self.states,
                u,
                W,
                self._P,
                self.sim_dt,
                self.n_substeps,
                self._X_next,
                self._status,
                self.max_tilt,
                self.max_swing,
            )
        X = self.states
        X[active] = self._X_next[active]
        self._sim_step[active] += self.n_substeps
        self._ctrl_step[active] += 1
        self.last_actions[active] = a[active]
        self.last_inputs[active] = u[active]
        shared = active & self._on_shared_grid & (self._ctrl_step < self._shared_grid.shape[0])
        self.references[shared] = self._shared_grid[self._ctrl_step[shared]]
        for i in np.flatnonzero(active & ~shared):
            self.references[i] = self._reference(i, self._ctrl_step[i])
        obs = np.empty((self.num_envs, OBS_DIM), dtype=np.float32)
        terms = np.zeros((self.num_envs, 4))
        status = np.where(active, self._status, 0).astype(np.int8)
        post_step_batch(
            X,
            self.references,
            self.last_actions,
            self.hover_action,
            self.winds,
            self._P,
            self.config.weights_array,
            self.config.bounds_array,
            status,
            OBS_SCALE_ARRAY,
            obs,
            self.disturbances,
            terms,
            self._reasons,
            self._errors,
        )
        self._observe(np.flatnonzero(active), obs)
        self._recorder.add(active, self._ctrl_step * self.ctrl_dt, self._errors, self._swings(), effort)
        return obs, terms

    # ------------------------------------------------------------------ infos
    def _infos_arrays(self, errors: np.ndarray | None = None) -> dict:
        return {
            "time": self._ctrl_step * self.ctrl_dt,
            "state": self.states.copy(),
            "reference": self.references.copy(),
            "disturbance": self.disturbances.copy(),
            "wind": self.winds.copy(),
            "input": self.last_inputs.copy(),
            "position_error": self._reset_errors() if errors is None else errors.copy(),
        }

    def _reset_errors(self) -> np.ndarray:
        """||r_d - r|| per row as the single env's reset info computes it (np.linalg.norm of one
        vector is sqrt(x.dot(x)); along an axis it sums otherwise, 1 ulp apart)."""
        d = self.references[:, 0] - self.states[:, :3]
        return np.sqrt(np.array([row.dot(row) for row in d]))

    def _infos(self, reasons: np.ndarray, terms: np.ndarray | None, mask: np.ndarray, errors=None) -> dict:
        infos = self._infos_arrays(errors)
        infos["termination_code"] = reasons.astype(np.int64)
        return self._infos_from(infos, terms, mask)

    def _infos_from(self, infos: dict, terms: np.ndarray | None, mask: np.ndarray | None) -> dict:
        """infos (the `_infos_arrays` keys and termination_code) completed in place: the reasons,
        the reward terms and the masks (each its own array: rows of one block; mask None: all True)."""
        codes = infos["termination_code"]
        if codes.any():
            infos["termination_reason"] = _REASON_ARRAY[codes]
        else:  # the common step: a copy of the all-NONE array (indexing objects cost ~10 us)
            if self._no_reasons is None or self._no_reasons.shape[0] != self.num_envs:
                self._no_reasons = _REASON_ARRAY[np.zeros(self.num_envs, dtype=np.int64)]
            infos["termination_reason"] = self._no_reasons.copy()
        terms = np.zeros((self.num_envs, len(REWARD_TERMS))) if terms is None else terms
        keys = [*infos, "reward_terms"]
        if mask is None:
            masks = np.ones((len(keys) + len(REWARD_TERMS), self.num_envs), dtype=bool)
        else:
            masks = np.empty((len(keys) + len(REWARD_TERMS), self.num_envs), dtype=bool)
            masks[:] = mask
        # As the sync env gives the single env's dict: an array and its mask per term.
        reward_terms = {}
        for k, name in enumerate(REWARD_TERMS):
            reward_terms[name] = terms[:, k]
            reward_terms[f"_{name}"] = masks[len(keys) + k]
        infos["reward_terms"] = reward_terms
        for key, row in zip(keys, masks, strict=False):
            infos[f"_{key}"] = row
        return infos

    def _episode_infos(self, infos: dict, done: np.ndarray, terminated: np.ndarray) -> None:
        result = self._recorder.episode(terminated, self._durations, self.max_position_error)
        for key in EPISODE_METRIC_KEYS:
            infos[key] = np.where(done, result[key], 0.0)
            infos[f"_{key}"] = done.copy()
        codes = infos["termination_code"]
        texts = _REASON_TEXT[codes].astype(f"<U{int(_REASON_TEXT_LENGTH[codes].max())}")
        infos["termination_message"] = np.where(done, texts, "")
        infos["_termination_message"] = done.copy()

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One rgb frame (H, W, 3) uint8 per environment, or None without a render_mode."""
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self.render_mode)
        return tuple(
            self._renderer.draw(
                self.states[i],
                self.params[i].l,
                self.references[i, 0],
                self.winds[i, 0],
                self._ctrl_step[i] * self.ctrl_dt,
            )
            for i in range(self.num_envs)
        )

    def close_extras(self, **kwargs) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
