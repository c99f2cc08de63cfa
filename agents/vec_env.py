"""stable-baselines3 `VecEnv` over the native vector environment, optionally with a residual.

    venv = make_sb3_vec_env("UAVPayloadRandomized-v0", n_envs=16, base="dobc", seed=0)
    venv = make_sb3_vec_env("UAVPayloadRandomized-v0", n_envs=16, base="dobc-tuned", seed=0)
    model = PPO("MlpPolicy", VecNormalize(venv), ...)

All N environments step in one compiled call (`uav_payload_env.vector_env`), and with `base` the
baseline controller of every environment is evaluated in one compiled call too
(`baselines.batched`), so training does not pay for N Python environments and N controllers.
The residual action follows `agents.residual` exactly (same `combine` and observation layout).

SB3 conventions: automatic reset in the same step, `info["terminal_observation"]` (augmented
with the baseline's values of the previous step when extras are on: only the value bootstrap at
a time limit uses it), `info["TimeLimit.truncated"]`, `info["episode"]` = {r, l, t}, and the
episode metrics of `TrackingMetrics` as flat keys in the info of the step that ends an episode.
"""

from __future__ import annotations

import math
import time

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from baselines.policy import BaselinePolicy
from uav_payload_env.kernels.env_step import REWARD_TERMS
from uav_payload_env.metrics import EPISODE_METRIC_KEYS
from uav_payload_env.vector_env import UAVPayloadVectorEnv, _all_finite

from .held_step import RESIDUAL_CODES, AgentStep, command_rows, held_step_batch, held_step_buffers
from .residual import (
    ObservationExtras,
    ResidualInterface,
    augment_observation,
    check_action_repeat,
    observation_space_with,
)

__all__ = ["SB3VectorEnv", "make_sb3_vec_env"]


def _is_default(value, default: float) -> bool:
    """value is the scalar default, written as a number or as equal numbers per channel."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return array.ndim <= 1 and array.size >= 1 and bool(np.all(array == default))


def _penalty(name: str, value) -> float:
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return float(value)


def _per_channel(name: str, value) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape not in ((), (1,), (4,)):
        raise ValueError(f"{name} must be a number or 4 numbers (one per channel), got shape {array.shape}")
    return np.broadcast_to(array, (4,)).copy()


class SB3VectorEnv(VecEnv):
    """Adapter: a `UAVPayloadVectorEnv` (SAME_STEP autoreset) as an SB3 `VecEnv`.

    Args:
        venv: the vector env; it is switched to SAME_STEP autoreset.
        base: None (the agent commands the UAV directly), a base name of `baselines.policy.BASES`
            ("reference", "dobc", "reference-tuned", "dobc-tuned", "dobc-oracle") or a
            BaselinePolicy. The oracle is given the vector env's `disturbances` (N, 6) [N], the
            wind drag (d_v, d_p) at the current states and winds, at every step.
        residual, residual_scale, setpoint_scale, accel_scale, action_repeat, include_d_hat,
            include_base_action, include_d_hat_rate: as `agents.residual.ResidualWrapper`.
            action_repeat also applies without a base (the agent's action is held).
        residual_penalty: c >= 0: c ||a||^2 is subtracted from the agent's reward at every control
            step its residual a is applied (so a residual is only kept where it pays); the episode
            returns and metrics in the infos are the environment's, without it.
        residual_rate_penalty: c >= 0: c ||a_k - a_(k-1)||^2 off the agent's reward at each agent
            step after an episode's first (a smoothness cost on the held residual's jumps).
        fused: run each agent step as one compiled call for baseline, residual and environment
            (`agents.held_step`) where it applies (base "reference" or "dobc" kinds, no
            base-action extra, the vector env's common case); the same bits as the general path
            (False), which takes one vector env step and two baseline calls per control step.
    """

    def __init__(
        self,
        venv: UAVPayloadVectorEnv,
        base: str | BaselinePolicy | None = None,
        residual_scale: float | np.ndarray = 0.1,
        include_d_hat: bool = False,
        include_base_action: bool = False,
        residual: str = "torque",
        setpoint_scale: float | np.ndarray = 0.1,
        accel_scale: float | np.ndarray = 1.0,
        action_repeat: int = 1,
        include_d_hat_rate: bool = False,
        residual_penalty: float = 0.0,
        residual_rate_penalty: float = 0.0,
        fused: bool = True,
    ) -> None:
        from gymnasium.vector import AutoresetMode

        venv.autoreset_mode = AutoresetMode.SAME_STEP
        venv.metadata = dict(venv.metadata, autoreset_mode=AutoresetMode.SAME_STEP)  # what wrappers read
        self.venv = venv
        self.base = None
        self.interface = None
        self.extras = None
        self.action_repeat = check_action_repeat(action_repeat)
        self.residual_penalty = _penalty("residual_penalty", residual_penalty)
        self.residual_rate_penalty = _penalty("residual_rate_penalty", residual_rate_penalty)
        flags = {"include_d_hat": include_d_hat, "include_base_action": include_base_action,
                 "include_d_hat_rate": include_d_hat_rate, "fused": fused}  # fmt: skip
        for name, value in flags.items():
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {type(value).__name__} {value!r}")
        if base is None:  # the residual's options shape a residual over a base: without one they would do nothing
            given = [name for name, value, default in (
                ("residual", residual, "torque"), ("include_d_hat", include_d_hat, False),
                ("include_base_action", include_base_action, False), ("include_d_hat_rate", include_d_hat_rate, False),
            ) if value != default]  # fmt: skip
            scales = [("residual_scale", residual_scale), ("setpoint_scale", setpoint_scale),
                      ("accel_scale", accel_scale)]  # fmt: skip
            given += [name for (name, value), default in zip(scales, (0.1, 0.1, 1.0), strict=True)
                      if not _is_default(value, default)]  # fmt: skip
            if given:
                raise ValueError(f"{', '.join(given)}: only for a residual over a base, and base is None (the "
                                 "agent commands the UAV directly)")  # fmt: skip
        self._previous_actions = None  # the last agent step's residual, per row (None: episode start)
        obs_space = venv.single_observation_space
        action_space = venv.single_action_space
        if base is not None:
            if getattr(venv, "action_mode", "inputs") != "inputs":
                raise ValueError(
                    f"a residual over {base!r} adds to the controller's inputs, but the environment's action_mode "
                    f"is {venv.action_mode!r}; make it with action_mode='inputs' (the default)"
                )
            self.base = base if isinstance(base, BaselinePolicy) else BaselinePolicy(base, venv)
            self.residual_scale = _per_channel("residual_scale", residual_scale)
            self.interface = ResidualInterface.make(residual, venv.limits, residual_scale, setpoint_scale, accel_scale)
            self.step_size = self.interface.scale if residual == "torque" else None
            self.extras = ObservationExtras(
                self.base, venv.limits, venv.ctrl_dt, include_d_hat, include_base_action, include_d_hat_rate
            )
            obs_space = observation_space_with(obs_space, self.extras.size)
            action_space = gym.spaces.Box(-1.0, 1.0, (self.interface.action_dim,), np.float32)
        super().__init__(venv.num_envs, obs_space, action_space)
        self._actions = np.zeros((self.num_envs, action_space.shape[0]), dtype=np.float32)
        self._no_penalty = np.zeros(self.num_envs)  # never written (a read-only array would compile anew)
        self._u_base = np.zeros((self.num_envs, 4))
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._term_sums = np.zeros((self.num_envs, len(REWARD_TERMS)))  # each episode's reward terms so far
        self._start = time.time()
        self._last_obs = None
        self.fused = (
            bool(fused)
            and self.base is not None
            and not self.base.needs_disturbance
            and not self.extras.include_base_action
        )
        self._fused_buffers = None
        self._held_threads = None
        self._held_threads_mode = None
        self._failed = None  # the error of a step that stopped part-way: reset() before the next
        if "render_fps" in venv.metadata:  # SB3's VecVideoRecorder reads it (default 30)
            self.metadata["render_fps"] = venv.metadata["render_fps"]

    def _observe(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        if self.base is None:
            return obs
        # The oracle's disturbance: UAVPayloadVectorEnv.disturbances, which also holds the new
        # episode's initial value in rows that were just reset (info["disturbance"] does not).
        disturbance = self.venv.disturbances if self.base.needs_disturbance else None
        self.base.observe(obs, episode_start=episode_start, disturbance=disturbance)
        return self.extras(obs, episode_start)

    def reset(self):
        seeds = self._seeds
        seed_arg = None if all(s is None for s in seeds) else [s for s in seeds]
        options = list(self._options)  # set_options(): one dict per environment, for this reset only
        plain = np.array([not o for o in options], dtype=bool)
        if plain.all():
            obs, _ = self.venv.reset(seed=seed_arg)
        else:  # every row reset once, with its own seed and options (the rows' generators are their own)
            if plain.any():
                self.venv.reset(seed=seed_arg, options={"reset_mask": plain})
            for i in np.flatnonzero(~plain):
                obs, _ = self.venv.reset(
                    seed=seed_arg, options={**options[i], "reset_mask": np.arange(self.num_envs) == i}
                )
        self._reset_seeds()
        self._reset_options()
        self._returns[:] = 0.0
        self._term_sums[:] = 0.0
        self._lengths[:] = 0
        self._last_obs = self._observe(obs, np.ones(self.num_envs, dtype=bool))
        self._fresh_rows = np.ones(self.num_envs, dtype=bool)
        self._failed = None
        return self._last_obs

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        shape = (self.num_envs, self.action_space.shape[0])
        if actions.shape != shape and not (self.num_envs == 1 and actions.shape == shape[1:]):
            raise ValueError(f"actions must have shape {shape}, got {actions.shape}")
        if not np.issubdtype(actions.dtype, np.number) or np.issubdtype(actions.dtype, np.complexfloating):
            raise ValueError(f"actions must be real numbers, got dtype {actions.dtype}")
        self._actions = actions

    def env_actions(self, actions: np.ndarray) -> np.ndarray:
        """The vector env's actions for the agent's `actions` (the residual combined with the base)
        at the current observations."""
        actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, self.action_space.shape[0])
        if self.base is None:
            return actions
        env_actions, self._u_base = self.interface.command(self.base, actions, self.venv.limits)
        return env_actions

    def _penalties(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The agent's penalty per control step (n,) and its once-per-agent-step rate penalty (n,),
        or None for the latter when there is none (and then the former is one array of zeros
        that no caller writes)."""
        n = self.num_envs
        if self.residual_penalty == 0 and self.residual_rate_penalty == 0:
            return self._no_penalty, None
        # In the agent's reward only: returns and metrics stay the environment's.
        a = np.clip(np.asarray(self._actions, dtype=np.float64), -1.0, 1.0).reshape(n, -1)
        penalty = self.residual_penalty * np.sum(a * a, axis=1)
        step_penalty = np.zeros(n)
        if self.residual_rate_penalty > 0:
            if self._previous_actions is not None:
                change = a - self._previous_actions
                step_penalty = self.residual_rate_penalty * np.sum(change * change, axis=1)
                step_penalty[self._fresh_rows] = 0.0
            self._previous_actions = a
        return penalty, step_penalty

    def step_wait(self):
        if self._failed is not None:
            raise RuntimeError(f"the last step stopped part-way ({self._failed}): call reset() before stepping again")
        if self.fused and self.venv.held_step_possible(self.action_repeat):
            return self._step_fused()
        return self._step_general()

    def _step_fused(self):
        """step_wait as one compiled call (`agents.held_step`), the same bits as `_step_general`."""
        venv, n, k = self.venv, self.num_envs, self.action_repeat
        actions = np.asarray(self._actions, dtype=np.float64).reshape(n, self.action_space.shape[0])
        if not _all_finite(actions):  # before any wind is sampled or noise drawn (compiled: 1 us)
            bad = np.flatnonzero(~np.all(np.isfinite(actions), axis=1))
            raise ValueError(f"actions must be finite; rows {bad.tolist()} are not")
        penalty, step_penalty = self._penalties()
        buf = self._fused_buffers
        if buf is None or buf.block.shape[1] != k * venv.n_substeps:
            buf = held_step_buffers(
                n, actions.shape[1], k * venv.n_substeps, self._returns, self._lengths, self._term_sums
            )
            self._fused_buffers = buf
        venv.sample_wind_block(k * venv.n_substeps, buf.block)
        wind = venv.fused_wind_arrays(k * venv.n_substeps)
        obs = np.empty((n, 36), dtype=np.float32)
        total = np.zeros(n)
        if self._held_threads is None or self._held_threads_mode != venv.thread_mode:
            self._held_threads = venv.thread_choice()  # its own timings: a held step is k env steps and more
            self._held_threads_mode = venv.thread_mode
        agent = AgentStep(k, RESIDUAL_CODES[self.interface.kind], self.interface.scale, actions, penalty)
        env = venv.kernel_arrays()
        arrays = self.base.kernel_arrays()
        # Plain tuples, as the compiled step takes them at its cheapest (`uav_payload_env.kernels`).
        bundles = (agent, venv.kernel_settings(), env, venv.episode_recorder.kernel_arrays(), wind, arrays, buf)
        with self._held_threads.timed():
            code = held_step_batch(*(tuple(bundle) for bundle in bundles), obs, total)
        if code != 0:  # the kernel's own check (the one above passed): nothing was stepped
            raise RuntimeError(f"held_step_batch refused the actions (code {code})")
        n_bad, n_ended, last_end = (int(v) for v in buf.summary)
        if n_bad:
            self._failed = f"the baseline's command is not finite in rows {np.flatnonzero(buf.bad).tolist()}"
            raise ValueError(f"{self._failed}; the agent step stopped part-way (call reset() before stepping again)")
        terminated, truncated, ended = buf.terminated, buf.truncated, buf.ended.copy()
        info_list = [{} for _ in range(n)]
        U_cmd = arrays.U
        if n_ended:
            rows = np.flatnonzero(ended)
            final = venv.episode_metrics(terminated)
            for i in rows:
                terminal = obs[i].copy()
                if self.extras.size:
                    if buf.end_step[i] == 0:  # the agent's last observation's extras
                        terminal = np.concatenate([terminal, self._last_obs[i, terminal.shape[0] :]])
                    else:  # those of the observation one control step before the end
                        terminal = self._terminal_extras(terminal, buf.D_prev[i], buf.D_prev2[i])
                info = {key: float(final[key][i]) for key in EPISODE_METRIC_KEYS}
                info["terminal_observation"] = terminal
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                info["termination_code"] = int(env.reasons[i])
                info["episode"] = {
                    "r": float(self._returns[i]),
                    "l": int(self._lengths[i]),
                    "t": round(time.time() - self._start, 6),
                }
                info["episode_reward_terms"] = dict(zip(REWARD_TERMS, self._term_sums[i].tolist(), strict=True))
                info_list[i] = info
            self._returns[ended] = 0.0
            self._lengths[ended] = 0
            self._term_sums[ended] = 0.0
            venv.restart_rows(ended, obs)
            self.base.restart_rows(obs, rows)
            # The baseline's last command of each row, as the general path leaves it: for a row
            # whose episode ended before the last control step the general path runs (the hold's
            # last, or the last row's end when every row ended), computed and ignored on its new
            # first observation.
            last = last_end if n_ended == n else k - 1
            early = np.flatnonzero(ended & (buf.end_step < last))
            if early.size:
                command_rows(early, agent.residual_kind, agent.residual_scale, buf.residuals, arrays)
                self.base.restart_rows(obs, early)  # the general path restarts them last
                venv.held_rows_observed(early)
        self._u_base = U_cmd.copy()
        new_obs = self.extras.append_fused(obs, arrays.D, buf.D_prev, ended)
        self._last_obs = new_obs
        self._fresh_rows = ended.copy()
        if step_penalty is not None:
            total -= step_penalty
        return new_obs, total.astype(np.float32), ended, info_list

    def _terminal_extras(self, obs_row: np.ndarray, d_hat: np.ndarray, d_hat_before: np.ndarray) -> np.ndarray:
        """obs_row with the extras of an observation whose d_hat was `d_hat`, one control step
        after `d_hat_before` (as `ObservationExtras` appends them)."""
        rate = (d_hat - d_hat_before) / self.extras.ctrl_dt if self.extras.include_d_hat_rate else None
        return augment_observation(obs_row, d_hat, None, self.venv.limits, self.extras.include_d_hat, False, rate)

    def _step_general(self):
        n = self.num_envs
        total = np.zeros(n)
        ended = np.zeros(n, dtype=bool)  # rows whose episode ended in this agent step: held
        info_list = [{} for _ in range(n)]
        previous = self._last_obs
        penalty, step_penalty = self._penalties()  # per control step, once per agent step
        for j in range(self.action_repeat):
            active = None if j == 0 or not ended.any() else ~ended
            try:
                obs, rewards, terminated, truncated, infos = self.venv.step(self.env_actions(self._actions), active)
            except ValueError as error:
                if j > 0:  # the earlier control steps of the hold were applied
                    self._failed = str(error)
                    raise ValueError(
                        f"{error}; the agent step stopped part-way (call reset() before stepping again)"
                    ) from None
                raise
            dones = terminated | truncated
            total += rewards - np.where(ended, 0.0, penalty)
            self._returns += rewards
            self._lengths += ~ended
            self._add_terms(infos, dones, ended)
            if dones.any():
                self._finish(dones, terminated, truncated, infos, previous, info_list)
            ended |= dones
            # Rows that ended are shown their new episode's first observation again: their
            # baseline restarts from it each time, which leaves it as after one restart.
            new_obs = self._observe(obs, ended)
            if ended.all():
                break
            previous = new_obs
        self._last_obs = new_obs
        self._fresh_rows = ended.copy()  # their next action is their new episode's first
        if step_penalty is not None:
            total -= step_penalty
        return new_obs, total.astype(np.float32), ended, info_list

    def _finish(self, dones, terminated, truncated, infos, previous, info_list) -> None:
        final = infos["final_info"]
        final_obs = infos["final_obs"]
        for i in np.flatnonzero(dones):
            terminal = final_obs[i]
            if self.base is not None and previous.shape[1] > terminal.shape[0]:
                terminal = np.concatenate([terminal, previous[i, terminal.shape[0] :]])
            info = {key: float(final[key][i]) for key in EPISODE_METRIC_KEYS}
            info["terminal_observation"] = terminal
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            info["termination_code"] = int(final["termination_code"][i])
            info["episode"] = {
                "r": float(self._returns[i]),
                "l": int(self._lengths[i]),
                "t": round(time.time() - self._start, 6),
            }
            info["episode_reward_terms"] = dict(zip(REWARD_TERMS, self._term_sums[i].tolist(), strict=True))
            info_list[i] = info
        self._returns[dones] = 0.0
        self._lengths[dones] = 0
        self._term_sums[dones] = 0.0

    def _add_terms(self, infos: dict, dones: np.ndarray, ended: np.ndarray) -> None:
        """Add a control step's reward terms to each row's episode sums (an ended row's from its
        final info: the top-level infos of a reset row describe its new episode)."""
        terms = infos.get("reward_terms")
        if terms is None:
            return
        final = infos.get("final_info", {}).get("reward_terms") if dones.any() else None
        for k, name in enumerate(REWARD_TERMS):
            values = np.where(dones, final[name], terms[name]) if final is not None else terms[name]
            self._term_sums[:, k] += np.where(ended, 0.0, values)

    def get_images(self) -> list[np.ndarray | None]:
        """One rgb frame (H, W, 3) uint8 per environment (SB3's `render()` tiles them and
        `VecVideoRecorder` records them), or None per environment without a render_mode."""
        frames = self.venv.render()
        return [None] * self.num_envs if frames is None else list(frames)

    def close(self) -> None:
        self.venv.close()

    # The environments are rows of one native vector env, not objects of their own: an attribute
    # or method is the vector env's, for all rows at once (its arrays have a row per environment).
    # So these take every environment (indices None or all of them) and refuse a subset, which
    # SB3's semantics would read as "only these environments".

    def _all_indices(self, what: str, indices) -> list[int]:
        chosen = list(self._get_indices(indices))
        if sorted(chosen) != list(range(self.num_envs)):
            raise ValueError(
                f"{what}: the {self.num_envs} environments are rows of one UAVPayloadVectorEnv, whose "
                f"attributes and methods are shared; indices={indices!r} picks only some of them. Use "
                "indices=None, and the rows of its per-environment arrays (e.g. states[i])"
            )
        return chosen

    def get_attr(self, attr_name, indices=None):
        value = getattr(self.venv, attr_name)
        return [value for _ in self._all_indices(f"get_attr({attr_name!r})", indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        self._all_indices(f"set_attr({attr_name!r})", indices)
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        chosen = self._all_indices(f"env_method({method_name!r})", indices)
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)  # once, for every row
        return [result for _ in chosen]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


def make_sb3_vec_env(
    env_id: str,
    n_envs: int,
    base: str | None = None,
    seed: int | None = None,
    env_kwargs: dict | None = None,
    **residual_kwargs,
) -> SB3VectorEnv:
    """Build the native vector env of a registered id and adapt it for SB3 (seeds seed, seed+1, ...)."""
    import uav_payload_env

    if env_id not in uav_payload_env.ENV_IDS:
        raise ValueError(f"unknown environment id {env_id!r}; available: {sorted(uav_payload_env.ENV_IDS)}")
    venv = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", **(env_kwargs or {}))
    sb3_env = SB3VectorEnv(venv.unwrapped if hasattr(venv, "unwrapped") else venv, base=base, **residual_kwargs)
    if seed is not None:
        sb3_env.seed(seed)
    return sb3_env
