"""Tune the baselines' gains with Optuna on the training task.

    python -m baselines.tune --base dobc --out runs/tune/dobc           # about 13 min, 1 process
    python -m baselines.tune --base dobc --out runs/tune/dobc --n-workers 2
    python -m baselines.tune --base dobc --storage postgresql://user:pw@host/db --study-name dobc

What is searched: the gains of `ControllerGains` per channel group as a natural frequency
omega_n, a damping ratio zeta and one tanh bound (kp = K1 K2 = omega_n^2, kd = K3 K4 = 2 zeta
omega_n, K1 = K3 = the bound of each term of Eqs. 25/28): the passive x/y loop (shared by x and
y), z, roll/pitch (shared), yaw, plus the tilt limit of Eqs. 29-30; for DOBC also the observer
gain: Eq. 32's L or `design_gain` with one decay rate for the horizontal and one for the vertical
disturbance components (pole placement of -L B_d, Eq. 19). Trial 0 is the hand-chosen default
(`ControllerGains()` and Eq. 32's L), so the study never ends below it.

What is maximized: the environment's own return (tracking + swing + effort + termination, the
reward a learned policy optimizes), mean over a fixed set of episodes of `UAVPayloadRandomized-v0`
with seeds TUNE_SEED_BASE + i (3,000,000 + i, `uav_payload_env.scenarios`: disjoint from the
training environments' seeds >= 2**31, train.py's evaluation seeds 1,000,000 + i and the
benchmark's 2,000,000 + i); the record's held-out check uses VALIDATION_SEED_BASE + i. All
episodes of a trial run in one native vector env with the batched controller (per control step one
compiled call for the controllers, one for the environments). IAE, ISE, ITAE, RMSE, swing, effort
and failures are stored as trial user attributes.

Two constraints, not part of the value. (1) No failed episode: the termination penalty (100) is
smaller than the tracking cost of the rest of a mission (about 20 per second of flight at 0.2 m
of error), so an episode that ends early can score a higher return than one that flies to the
end. (2) The mean maximum payload swing at most SWING_MARGIN_DEG (2 deg) above the default gains'
(trial 0's): the return's swing term is small against its tracking term, and the return alone
buys IAE with swing (docs/tuning.md). With the TPE sampler both are Optuna constraints (trials
that break one rank below every trial that keeps both); the chosen gains are the best trial that
keeps both (`choose_best`). CMA-ES takes no constraints: there they only enter the final choice.

Pruning: each trial reports the mean return so far of its whole episode set at 25%, 50% and 75%
of the mission (partial episodes, all in the same batch, which costs nothing: reporting after
chunks of episodes instead would split the batch and make a trial about 2.5x slower); the median
pruner stops trials below the median of the earlier ones at the same point.

Storage: by default a journal file DIR/study.journal (no server); the same command again resumes
the study and adds --n-trials trials. `--storage URL` (an Optuna RDB URL, e.g. PostgreSQL) lets
any number of processes on any number of machines work on one study; `--n-workers K` starts K
local processes, which share this command's --n-trials. The study machinery (storage, workers,
signals, the faults a study survives) is `baselines.study`'s: a trial whose worker died is failed
and retried once, a lost database connection is retried for --storage-retry-s. Ctrl-C or
SIGTERM: the first stops the study after its running trial and writes the outputs (exit 130), a
second stops at once (`baselines.study.TuneStop`).

Outputs in DIR: <base>.json (the gains file, `baselines.gains`), <base>_study.png (objective
over trials; IAE against control effort with the chosen trial marked), trials.csv, and
workers/<host>-<pid>.json (which trials each worker ran and the best trial it found). The shipped
files are copies: baselines/tuned/<base>.json and <base>_study.png (docs/tuning.md).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import platform
import signal
import socket
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

from .cli import import_held

# numba (llvmlite's C++), numpy and gymnasium load here, before main: a Ctrl-C while they do waits
# for them (a KeyboardInterrupt inside a native import can abort the process or leave a module
# half-imported; baselines.cli.StopControl), then stops the tuner with one line.
try:
    import_held("numpy", "numba", "gymnasium", "uav_payload_env", "baselines.batched")
except KeyboardInterrupt:
    if __name__ != "__main__":
        raise
    print("\ninterrupted; nothing was started", file=sys.stderr)
    sys.exit(130)

import numpy as np  # noqa: E402

from baselines.cli import DefaultsHelpFormatter, invoked_as, output_directory, quiet_interrupt  # noqa: E402
from uav_payload_env.io import atomic_write_bytes, atomic_write_text  # noqa: E402
from uav_payload_env.scenarios import TUNE_SEED_BASE  # noqa: E402

from .controllers import ControllerGains  # noqa: E402
from .gains import ObserverDesign, TunedGains  # noqa: E402
from .policy import BaselinePolicy  # noqa: E402
from .study import (  # noqa: E402
    EXIT_OUTPUT_ERROR,
    EXIT_STORAGE_UNAVAILABLE,
    OWNER_ATTR,
    STORAGE_RETRY_S,
    OutputError,
    StorageUnavailable,
    TuneStop,
    check_output_dir,
    check_study_config,
    counts,
    create_or_load_study,
    fail_orphaned_trials,
    finish_trials,
    hide_password,
    output_file,
    owned,
    quiet_interrupted_trials,
    record_output_dir,
    retry_seconds,
    run_processes,
    say,
    snapshot,
    study_names,
    unavailable_storage_in,
    without_waiting,
    worker_main,
    worker_seed,
)

__all__ = [
    "SEARCH_SPACE",
    "TRAIN_ENV_ID",
    "TUNE_SEED_BASE",
    "VALIDATION_SEED_BASE",
    "EpisodeSet",
    "choose_best",
    "default_params",
    "main",
    "params_to_gains",
    "params_to_observer",
    "violations",
]

TRAIN_ENV_ID = "UAVPayloadRandomized-v0"
VALIDATION_SEED_BASE = TUNE_SEED_BASE + 500_000
N_REPORTS = 4  # the mean return is reported at 1/4, 2/4, 3/4 of the mission; the value is the 4th

# name -> (low, high, log scale). Channel groups: xy (passive, Eq. 28), z, att (phi and theta),
# yaw (psi) (active, Eq. 25); omega [rad/s], zeta [-], bound [m/s^2 or rad/s^2], tilt [deg].
SEARCH_SPACE: dict[str, tuple[float, float, bool]] = {
    "xy_omega": (0.5, 6.0, True),
    "xy_zeta": (0.4, 2.0, False),
    "xy_bound": (1.0, 8.0, True),
    "z_omega": (1.0, 10.0, True),
    "z_zeta": (0.4, 2.0, False),
    "z_bound": (2.0, 15.0, True),
    "att_omega": (4.0, 40.0, True),
    "att_zeta": (0.4, 2.0, False),
    "att_bound": (10.0, 200.0, True),
    "yaw_omega": (1.0, 20.0, True),
    "yaw_zeta": (0.4, 2.0, False),
    "yaw_bound": (5.0, 100.0, True),
    "max_tilt_deg": (15.0, 50.0, False),
}
# DOBC only: the observer's design and its decay rates [rad/s] (used with design "bandwidth").
OBSERVER_SPACE: dict[str, tuple[float, float, bool]] = {
    "observer_bw_horizontal": (1.0, 50.0, True),
    "observer_bw_vertical": (1.0, 50.0, True),
}
OBSERVER_DESIGNS = ("paper", "bandwidth")
SWING_MARGIN_DEG = 2.0  # the tuned gains may swing the payload this much more than the default
CONSTRAINTS = ["no failed episode", f"mean max payload swing <= the default's + {SWING_MARGIN_DEG} deg"]
METRIC_KEYS = ("iae", "ise", "itae", "rmse", "max_error", "max_swing_deg", "control_effort")


# ---------------------------------------------------------------------------------------------
# Search space <-> gains.


def default_params(base: str) -> dict:
    """The search parameters of the hand-chosen defaults (ControllerGains(), Eq. 32's L)."""
    params = {
        "xy_omega": 1.0, "xy_zeta": 1.0, "xy_bound": 3.0,
        "z_omega": 2.5, "z_zeta": 1.0, "z_bound": 6.0,
        "att_omega": 12.0, "att_zeta": 0.9, "att_bound": 60.0,
        "yaw_omega": 6.0, "yaw_zeta": 1.0, "yaw_bound": 30.0,
        "max_tilt_deg": 35.0,
    }  # fmt: skip
    if base == "dobc":
        # The bandwidths are unused with the paper's L; any value in range keeps the space fixed.
        params.update(observer_design="paper", observer_bw_horizontal=8.0, observer_bw_vertical=8.0)
    return params


def params_to_gains(params: dict) -> ControllerGains:
    """ControllerGains of search parameters: K1 = K3 = bound, K2 = omega^2 / K1, K4 = 2 zeta omega / K3."""

    def channel(prefix: str) -> tuple[float, float, float, float]:
        omega, zeta, bound = params[f"{prefix}_omega"], params[f"{prefix}_zeta"], params[f"{prefix}_bound"]
        return bound, omega**2 / bound, bound, 2 * zeta * omega / bound

    z, att, yaw, xy = channel("z"), channel("att"), channel("yaw"), channel("xy")
    active = [z, att, att, yaw]  # (z, phi, theta, psi)
    return ControllerGains(
        kp1_active=tuple(c[0] for c in active),
        kp2_active=tuple(c[1] for c in active),
        kd1_active=tuple(c[2] for c in active),
        kd2_active=tuple(c[3] for c in active),
        kp3_passive=(xy[0], xy[0]),
        kp4_passive=(xy[1], xy[1]),
        kd3_passive=(xy[2], xy[2]),
        kd4_passive=(xy[3], xy[3]),
        max_tilt=math.radians(params["max_tilt_deg"]),
    )


def params_to_observer(base: str, params: dict) -> ObserverDesign | None:
    """The observer design of search parameters (None for the Reference controller)."""
    if base != "dobc":
        return None
    if params["observer_design"] == "paper":
        return ObserverDesign("paper")
    h, v = params["observer_bw_horizontal"], params["observer_bw_vertical"]
    return ObserverDesign("bandwidth", (h, h, v, h, h, v))  # (d_v, d_p), each (x, y, z)


def suggest_params(trial, base: str) -> dict:
    """Draw a trial's parameters from SEARCH_SPACE (and OBSERVER_SPACE for DOBC)."""
    params = {name: trial.suggest_float(name, lo, hi, log=log) for name, (lo, hi, log) in SEARCH_SPACE.items()}
    if base == "dobc":
        params["observer_design"] = trial.suggest_categorical("observer_design", OBSERVER_DESIGNS)
        for name, (lo, hi, log) in OBSERVER_SPACE.items():
            params[name] = trial.suggest_float(name, lo, hi, log=log)
    return params


def make_policy(base: str, params: dict, env) -> BaselinePolicy:
    """The batched controller of `base` with the gains and observer of `params`."""
    gains = params_to_gains(params)
    observer = params_to_observer(base, params)
    tuned = TunedGains(base=base, gains=gains, observer=observer)
    return BaselinePolicy(base, env, gains=tuned)


# ---------------------------------------------------------------------------------------------
# Episode sets.


class EpisodeSet:
    """A fixed set of episodes (seeds seed_base + i) run in one native vector env.

    Args:
        n_episodes: number of episodes (= environments of the vector env).
        seed_base: episode i is reset with seed seed_base + i.
        env_id: a registered id.
        max_episode_steps: override the registered time limit (None: the mission's).
    """

    def __init__(
        self,
        n_episodes: int,
        seed_base: int = TUNE_SEED_BASE,
        env_id: str = TRAIN_ENV_ID,
        max_episode_steps: int | None = None,
        env_kwargs: dict | None = None,
    ) -> None:
        import gymnasium as gym

        import uav_payload_env  # noqa: F401  (registers the ids)

        kwargs = dict(env_kwargs or {})
        if max_episode_steps is not None:
            kwargs["max_episode_steps"] = int(max_episode_steps)
        vec = gym.make_vec(env_id, num_envs=int(n_episodes), vectorization_mode="vector_entry_point", **kwargs)
        self.env = vec.unwrapped if hasattr(vec, "unwrapped") else vec
        self.n_episodes = int(n_episodes)
        self.seed_base = int(seed_base)
        self.env_id = env_id
        self.steps = int(self.env.max_episode_steps)

    def run(self, policy: BaselinePolicy, report=None, n_reports: int = N_REPORTS) -> dict:
        """Fly every episode once with the policy.

        Args:
            policy: the controller.
            report: optional function (mean return so far, report index) called at the fractions
                1/n_reports .. (n_reports - 1)/n_reports of the episode length; it may raise
                (optuna.TrialPruned) to stop the run.

        Returns:
            Means over the episodes of "return" and METRIC_KEYS, "failures" (count),
            "failure_rate", "episodes", and "episode_returns" (list).
        """
        n = self.n_episodes
        obs, _ = self.env.reset(seed=[self.seed_base + i for i in range(n)])
        starts = np.ones(n, dtype=bool)
        returns = np.zeros(n)  # each episode's return so far; its final return once it ended
        finished = np.zeros(n, dtype=bool)
        records: list[dict | None] = [None] * n
        marks = {round(self.steps * (j + 1) / n_reports): j for j in range(n_reports - 1)}
        for step in range(1, 10 * self.steps + 1):
            actions, _ = policy.predict(obs, episode_start=starts)
            obs, rewards, terminated, truncated, infos = self.env.step(actions)
            returns[~finished] += rewards[~finished]
            starts = terminated | truncated  # NEXT_STEP autoreset: those rows start anew at the next step
            for i in np.flatnonzero(starts & ~finished):
                records[i] = {key: float(infos[key][i]) for key in (*METRIC_KEYS, "failed")}
                records[i]["return"] = float(returns[i])
                finished[i] = True
            if finished.all():
                break
            if report is not None and step in marks:
                report(float(np.mean(returns)), marks[step], partial=self._summary(records))
        else:
            raise RuntimeError(f"episodes did not end within {10 * self.steps} steps")
        return self._summary(records)

    def _summary(self, records: list) -> dict:
        done = [r for r in records if r is not None]
        out: dict = {"episodes": len(done)}
        for key in ("return", *METRIC_KEYS):
            out[key] = float(np.mean([r[key] for r in done])) if done else float("nan")
        failures = int(sum(r["failed"] > 0 for r in done))
        out["failures"] = failures
        out["failure_rate"] = failures / self.n_episodes
        out["episode_returns"] = [r["return"] for r in done]
        return out


# ---------------------------------------------------------------------------------------------
# Study.


@dataclass
class Config:
    """Everything a worker needs (picklable, for spawned processes)."""

    base: str
    storage: str
    study_name: str
    sampler: str
    seed: int
    episodes: int
    max_episode_steps: int | None
    out: str
    progress: bool
    pruner: str = "median"
    storage_retry_s: float = STORAGE_RETRY_S


def _constraints(trial) -> list[float]:
    # <= 0 is feasible (Optuna's convention): no failed episode, swing within the margin.
    return [float(trial.user_attrs.get("failure_rate", 1.0)), float(trial.user_attrs.get("swing_excess_deg", 0.0))]


def _sampler(name: str, seed: int):
    import optuna

    if name == "tpe":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            # Optuna >= 5 reads the constraint that _store sets on the trial; older versions need
            # the constraints function.
            old = {} if hasattr(optuna.trial.Trial, "set_constraint") else {"constraints_func": _constraints}
            return optuna.samplers.TPESampler(seed=seed, multivariate=True, n_startup_trials=10, **old)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    raise ValueError(f"unknown sampler {name!r}")


def _pruner(name: str = "median"):
    import optuna

    if name == "none":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(n_startup_trials=8, n_warmup_steps=0)


def _study_config(config: Config) -> dict:
    return {
        "base": config.base,
        "env_id": TRAIN_ENV_ID,
        "seed_base": TUNE_SEED_BASE,
        "episodes": config.episodes,
        "max_episode_steps": config.max_episode_steps,
        "search_space": {**SEARCH_SPACE, **(OBSERVER_SPACE if config.base == "dobc" else {})},
        "constraints": CONSTRAINTS,
    }


def load_existing_study(config: Config):
    """The study of config (--plot-only), never a new one: SystemExit when the storage has none of
    that name (a typo would otherwise create an empty study in a shared database)."""
    names = study_names(config.storage, config.storage_retry_s)
    if config.study_name not in names:
        raise SystemExit(f"--plot-only: the storage {hide_password(config.storage)} holds no study "
                         f"{config.study_name!r} (it holds {names})")  # fmt: skip
    return open_study(config)


def open_study(config: Config, seed: int | None = None, reached: bool = True):
    """Create or load the study; refuse one made for another base, episode set or space. `reached`:
    the storage answered this command before (a lost connection is retried, `baselines.study`)."""
    study = create_or_load_study(
        config.storage,
        retry_s=config.storage_retry_s,
        reached=reached,
        study_name=config.study_name,
        sampler=_sampler(config.sampler, config.seed if seed is None else seed),
        pruner=_pruner(config.pruner),
        direction="maximize",
    )
    return check_study_config(study, _study_config(config), config.study_name, config.storage)


def _default_swing(study, config: Config, episodes: EpisodeSet) -> float:
    """Mean max swing [deg] of the default gains on the episode set: trial 0's, or flown here."""
    for t in study.get_trials(deepcopy=False):
        if t.state.name == "COMPLETE" and t.params == default_params(config.base) and "max_swing_deg" in t.user_attrs:
            return float(t.user_attrs["max_swing_deg"])
    return episodes.run(make_policy(config.base, default_params(config.base), episodes.env))["max_swing_deg"]


def _objective(config: Config, episodes: EpisodeSet, worker: str):
    import optuna

    cache: dict[str, float] = {}

    def objective(trial) -> float:
        if "limit" not in cache:
            cache["limit"] = _default_swing(trial.study, config, episodes) + SWING_MARGIN_DEG
        trial.set_user_attr("swing_limit_deg", cache["limit"])
        params = suggest_params(trial, config.base)
        policy = make_policy(config.base, params, episodes.env)
        trial.set_user_attr("worker", worker)
        started = time.perf_counter()

        def report(value: float, index: int, partial: dict) -> None:
            trial.report(value, index)
            if trial.should_prune():
                _store(trial, partial, started, cache["limit"])
                raise optuna.TrialPruned()

        result = episodes.run(policy, report=report)
        _store(trial, result, started, cache["limit"])
        return result["return"]

    return objective


def _store(trial, result: dict, started: float, swing_limit: float) -> None:
    for key in ("return", *METRIC_KEYS, "failures", "failure_rate", "episodes"):
        if math.isfinite(result[key]):  # a pruned trial may have no finished episode yet
            trial.set_user_attr(key, result[key])
    swing = result["max_swing_deg"]
    excess = swing - swing_limit if math.isfinite(swing) else 0.0
    trial.set_user_attr("swing_excess_deg", excess)
    trial.set_user_attr("eval_s", round(time.perf_counter() - started, 3))
    if hasattr(trial, "set_constraint"):
        trial.set_constraint("failure_rate", result["failure_rate"])
        trial.set_constraint("swing_excess_deg", excess)


def default_trial(trials):
    """The complete trial of the default gains: trial 0, or its retry when trial 0's worker died
    (`baselines.study.fail_orphaned_trials`); None if there is none yet."""
    for t in trials:
        if t.state.name == "COMPLETE" and (t.number == 0 or t.system_attrs.get("retry_history", [None])[0] == 0):
            return t
    return None


def _swing_limit(trials) -> float:
    """The default's (trial 0's) mean max swing + SWING_MARGIN_DEG [deg]; inf if not known."""
    default = default_trial(trials)
    if default is not None and "max_swing_deg" in default.user_attrs:
        return default.user_attrs["max_swing_deg"] + SWING_MARGIN_DEG
    return math.inf


def violations(trial, swing_limit: float) -> tuple[float, float]:
    """(failure rate, swing excess over the limit [deg], >= 0); (0, 0) keeps both constraints."""
    swing = trial.user_attrs.get("max_swing_deg", math.inf)
    excess = 0.0 if swing_limit == math.inf else max(0.0, swing - swing_limit)
    return trial.user_attrs.get("failure_rate", 1.0), excess


def choose_best(study):
    """The trial whose gains are shipped: the best value among the complete trials that meet both
    constraints (no failed episode; mean max swing at most SWING_MARGIN_DEG above the default's,
    trial 0), else the fewest failures, then the smallest swing excess, then the best value; ties:
    the lowest number. Computed from the metrics, so it applies to any study of this tuner."""
    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if t.state.name == "COMPLETE"]
    if not complete:
        return None
    limit = _swing_limit(trials)
    return min(complete, key=lambda t: (*violations(t, limit), -t.value, t.number))


def run_worker(
    config: Config, index: int, n_trials: int, deadline: float | None, n_existing: int, stop: TuneStop | None = None
) -> dict:
    """One worker process: run up to n_trials trials on the shared study until the deadline, or
    until `stop` is requested (after the running trial); then the retries of trials whose worker is
    gone, and wait for the other workers' running trials (`baselines.study.finish_trials`).
    StorageUnavailable when the storage stops answering (`baselines.study.open_storage`)."""
    import numba
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    quiet_interrupted_trials()
    stop = stop or TuneStop()
    warnings.filterwarnings("ignore", message="Constraints have been set, but CmaEsSampler")
    worker = f"{socket.gethostname()}-{os.getpid()}"
    episodes = EpisodeSet(config.episodes, TUNE_SEED_BASE, TRAIN_ENV_ID, config.max_episode_steps)
    study = open_study(config, seed=worker_seed(config.seed, index, n_existing))
    objective = owned(_objective(config, episodes, worker), config.storage)
    mine: list[int] = []

    def reap(study, trial) -> None:  # after each trial: the trials of workers that are gone
        fail_orphaned_trials(study, config.storage)

    def optimize(n: int, timeout: float | None = None) -> None:
        study.optimize(
            objective,
            n_trials=n,
            timeout=timeout,
            catch=(ValueError, FloatingPointError),
            callbacks=[lambda s, t: mine.append(t.number), reap, stop.callback],
            show_progress_bar=config.progress and index == 0,
        )

    timeout = None if deadline is None else max(0.0, deadline - time.time())
    # One numba thread per worker: a trial's kernels are short (32 rows), and on a busy machine a
    # thread pool waiting at every step's barrier made one trial 6 s instead of 1.3 s; parallelism
    # comes from --n-workers.
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        if n_trials > 0 and (timeout is None or timeout > 0) and not stop.requested:
            optimize(n_trials, timeout)
        finish_trials(study, config.storage, None if stop.requested else optimize, wait=True)
    except Exception as exc:
        lost = unavailable_storage_in(exc)  # Optuna may raise another error while it handles it
        if lost is not None:
            raise lost from None
        raise
    finally:
        numba.set_num_threads(threads)
    best = choose_best(study)
    summary = {"worker": worker, "index": index, "trials": mine, "best_trial": None if best is None else best.number}
    path = Path(config.out) / "workers" / f"{worker}.json"
    try:
        with output_file(path):
            atomic_write_text(path, json.dumps(summary) + "\n")
    except OutputError as exc:  # a record of the worker's, not an output of the study: said, not fatal
        say(str(exc))
    return summary


def _stoppable_worker(config: Config, index: int, n_trials: int, deadline: float | None, n_existing: int) -> None:
    stop = TuneStop(quiet=True)  # SIGTERM: the first stops after the running trial, the second at once
    with stop.installed((signal.SIGTERM,)):
        run_worker(config, index, n_trials, deadline, n_existing, stop=stop)


def _spawned_worker(config: Config, index: int, n_trials: int, deadline: float | None, n_existing: int) -> None:
    worker_main(_stoppable_worker, config, index, n_trials, deadline, n_existing)


# ---------------------------------------------------------------------------------------------
# Outputs.


def _versions() -> dict:
    import gymnasium
    import numba
    import optuna

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent, timeout=10
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "optuna": optuna.__version__,
        "gymnasium": gymnasium.__version__,
        "git_commit": commit or None,
        "host": f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs",
    }


def _metrics(attrs: dict) -> dict:
    return {k: attrs[k] for k in ("return", *METRIC_KEYS, "failures", "failure_rate", "episodes") if k in attrs}


def _trial_seconds(study) -> float:
    total = 0.0
    for t in study.get_trials(deepcopy=False):
        if t.datetime_start is not None and t.datetime_complete is not None:
            total += (t.datetime_complete - t.datetime_start).total_seconds()
    return round(total, 1)


def write_outputs(
    config: Config, study, args: list[str], budget: dict, wall_s: float, validation_episodes: int
) -> Path | None:
    """Gains file, plot and trials.csv of the study in config.out; returns the gains file."""
    best = choose_best(study)
    out = Path(config.out)
    _write_csv(study, out / "trials.csv")
    if best is None:
        print("no complete trial yet: no gains file written", file=sys.stderr)
        return None
    default = default_trial(study.get_trials(deepcopy=False))
    validation = {}
    if validation_episodes > 0:
        episodes = EpisodeSet(validation_episodes, VALIDATION_SEED_BASE, TRAIN_ENV_ID, config.max_episode_steps)
        validation = {
            "seeds": f"{VALIDATION_SEED_BASE} + i, i < {validation_episodes}",
            "default": _metrics(episodes.run(make_policy(config.base, default_params(config.base), episodes.env))),
            "tuned": _metrics(episodes.run(make_policy(config.base, best.params, episodes.env))),
        }
    record = {
        "study": {
            "command": "python -m baselines.tune " + " ".join(args),
            "study_name": config.study_name,
            "storage": hide_password(config.storage),
            "sampler": config.sampler,
            "seed": config.seed,
            "pruner": "none"
            if config.pruner == "none"
            else f"median (n_startup_trials=8) on the mean return at 1/{N_REPORTS} .. 3/{N_REPORTS} of the mission",
            "objective": "maximize the mean episode return (tracking + swing + effort + termination)",
            "constraints": CONSTRAINTS,
            "choice": "the best value among complete trials meeting the constraints (baselines.tune.choose_best)",
            "env_id": TRAIN_ENV_ID,
            "training_seeds": f"{TUNE_SEED_BASE} + i, i < {config.episodes}",
            "episodes": config.episodes,
            "max_episode_steps": config.max_episode_steps,
            "trials": counts(study),
            "budget": budget,
            "wall_time_s": round(wall_s, 1),
            "trial_time_s": _trial_seconds(study),
            "search_space": _study_config(config)["search_space"],
        },
        "best": {
            "trial": best.number,
            "value": best.value,
            "params": best.params,
            "metrics": _metrics(best.user_attrs),
        },
        "default": None
        if default is None
        else {"trial": default.number, "value": default.value, "metrics": _metrics(default.user_attrs)},
        "validation": validation,
        "versions": _versions(),
    }
    tuned = TunedGains(
        base=config.base,
        gains=params_to_gains(best.params),
        observer=params_to_observer(config.base, best.params),
        record=record,
    )
    with output_file(out / f"{config.base}.json"):
        path = tuned.write(out / f"{config.base}.json")
    try:
        plot_study(study, best, out / f"{config.base}_study.png", config.base)
    except ImportError:
        print("matplotlib is not installed: no plot", file=sys.stderr)
    return path


def _write_csv(study, path: Path) -> None:
    trials = study.get_trials(deepcopy=False)
    names = sorted({k for t in trials for k in t.params})
    attrs = sorted({k for t in trials for k in t.user_attrs} - {OWNER_ATTR})  # the owner: while a trial runs
    path.parent.mkdir(parents=True, exist_ok=True)
    text = io.StringIO(newline="")
    w = csv.writer(text)
    w.writerow(["number", "state", "value", *names, *attrs])
    for t in trials:
        w.writerow([t.number, t.state.name, t.value, *(t.params.get(k) for k in names),
                    *(t.user_attrs.get(k) for k in attrs)])  # fmt: skip
    with output_file(path):
        atomic_write_text(path, text.getvalue())  # a signal while it is written leaves the old file


def plot_study(study, best, path: Path, base: str) -> None:
    """Two panels: -return over trials (log), and IAE against control effort of the complete
    trials, each marked by the constraints it keeps; the default and the chosen trial marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trials = study.get_trials(deepcopy=False)
    done = [t for t in trials if t.state.name == "COMPLETE"]
    limit = _swing_limit(trials)
    groups = {
        "meets both constraints": ("o", "tab:blue", [t for t in done if violations(t, limit) == (0.0, 0.0)]),
        f"swing > default + {SWING_MARGIN_DEG:g} deg": (
            "^",
            "tab:orange",
            [t for t in done if violations(t, limit)[0] == 0 and violations(t, limit)[1] > 0],
        ),
        "with failures": ("x", "tab:red", [t for t in done if violations(t, limit)[0] > 0]),
    }
    n_pruned = sum(t.state.name == "PRUNED" for t in trials)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for label, (marker, color, group) in groups.items():
        ax1.semilogy([t.number for t in group], [-t.value for t in group], marker, ms=3.5, color=color, label=label)
        effort = [t.user_attrs["control_effort"] for t in group]
        ax2.loglog(effort, [t.user_attrs["iae"] for t in group], marker, ms=3.5, color=color, label=label)
    running, best_so_far = [], math.inf
    for t in sorted(groups["meets both constraints"][2], key=lambda t: t.number):
        best_so_far = min(best_so_far, -t.value)
        running.append((t.number, best_so_far))
    if running:
        ax1.step(*zip(*running, strict=True), where="post", color="k", lw=1, label="best meeting both")
    ax1.set_xlabel(f"trial ({n_pruned} pruned, not shown)")
    ax1.set_ylabel("-(mean episode return)")
    ax1.set_title(f"{base}: objective over trials")
    ax1.legend(fontsize=8)
    zero = default_trial(trials)
    if zero is not None:
        ax2.loglog(
            zero.user_attrs["control_effort"], zero.user_attrs["iae"], "s", ms=10, mfc="none", color="k",
            label=f"default (trial {zero.number})",
        )  # fmt: skip
    ax2.loglog(
        best.user_attrs["control_effort"], best.user_attrs["iae"], "*", ms=15, color="gold", mec="k",
        label=f"chosen (trial {best.number})",
    )  # fmt: skip
    ax2.set_xlabel("control effort (mean of sum ||a - a_hover||^2 dt) [s]")
    ax2.set_ylabel("IAE (mean) [m s]")
    ax2.set_title("IAE against control effort, complete trials")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    image = io.BytesIO()
    fig.savefig(image, dpi=110, format="png")
    plt.close(fig)
    with output_file(path):
        atomic_write_bytes(path, image.getvalue())


# ---------------------------------------------------------------------------------------------
# Command line.

_SMOKE = {"--n-trials": 4, "--episodes": 4, "--max-episode-steps": 100, "--validation-episodes": 2}


def _smoke_value(parsed, flag: str, value):
    if parsed.smoke and value is None and flag in _SMOKE:
        return _SMOKE[flag]
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=invoked_as(None, "baselines.tune", "uav-tune"),
        description="Tune the gains of the Reference or DOBC controller with Optuna on the training task.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--base", choices=("dobc", "reference"), default="dobc", help="the controller whose gains are tuned")
    p.add_argument("--sampler", choices=("tpe", "cmaes"), default="tpe", help="Optuna sampler")
    p.add_argument("--pruner", choices=("median", "none"), default="median", help="Optuna pruner of unpromising trials")
    p.add_argument("--n-trials", type=int, default=None, help="trials this command adds (default 400; smoke 4)")
    p.add_argument(
        "--timeout",
        type=float,
        default=780.0,
        help="stop starting trials after this many seconds (0 or less: no limit)",
    )
    p.add_argument("--seed", type=int, default=0, help="sampler seed (each worker and resumed run derives its own)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per trial (default 32; smoke 4)")
    p.add_argument("--max-episode-steps", type=int, default=None, help="shorter episodes (default: the mission)")
    p.add_argument("--validation-episodes", type=int, default=None, help="held-out episodes (default 64; smoke 2)")
    p.add_argument("--out", type=output_directory, default=None, help="run directory (default runs/tune/<base>)")
    p.add_argument(
        "--storage",
        default=None,
        help="Optuna RDB URL, e.g. postgresql://user:pw@host:5432/db (default: a journal file in --out)",
    )
    p.add_argument("--study-name", default=None, help="default: <base>-gains")
    p.add_argument("--n-workers", type=int, default=1, help="local worker processes sharing --n-trials")
    p.add_argument("--storage-retry-s", type=retry_seconds, default=STORAGE_RETRY_S,
                   help="with --storage URL: how long a lost database connection is retried before the command "
                        "stops (writing the outputs of the trials it has read)")  # fmt: skip
    p.add_argument("--smoke", action="store_true", help="a few short trials (tests)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--plot-only", action="store_true", help="redraw DIR/<base>_study.png and trials.csv; no trials")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run (or resume) a study and write the gains file, plot and trials of its best trial."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(args_list)
    import_held("optuna")  # its import runs C code too; a Ctrl-C there waits for it (then: quiet_interrupt)
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    n_trials = _smoke_value(args, "--n-trials", args.n_trials)
    n_trials = 400 if n_trials is None else n_trials
    episodes = _smoke_value(args, "--episodes", args.episodes)
    episodes = 32 if episodes is None else episodes  # an explicit 0 is refused below, not replaced
    max_steps = _smoke_value(args, "--max-episode-steps", args.max_episode_steps)
    validation = _smoke_value(args, "--validation-episodes", args.validation_episodes)
    validation = 64 if validation is None else validation
    if n_trials < 0 or episodes < 1 or args.n_workers < 1 or validation < 0:
        parser.error("--n-trials and --validation-episodes must be >= 0, --episodes and --n-workers >= 1")
    if not 0 <= args.seed < 2**32:
        parser.error(f"--seed must be in [0, 2**32), got {args.seed}")
    if args.timeout is not None and not math.isfinite(args.timeout):
        parser.error(f"--timeout must be a number of seconds (0 or less: no limit), got {args.timeout}")
    if max_steps is not None and max_steps < 2:
        parser.error(f"--max-episode-steps must be >= 2, got {max_steps}")
    out = args.out or Path("runs") / "tune" / args.base
    if out.exists() and not out.is_dir():
        raise SystemExit(f"--out {out} exists and is not a directory")
    storage = args.storage or f"journal:{out / 'study.journal'}"
    if args.study_name == "":
        parser.error("--study-name must not be empty (leave it out for the default)")
    study_name = args.study_name or f"{args.base}-gains"
    if args.plot_only and args.storage is None and not (out / "study.journal").exists():
        raise SystemExit(f"--plot-only: {out} holds no study (study.journal) to plot")
    outputs = ("trials.csv", f"{args.base}.json", f"{args.base}_study.png", "workers")
    claim = check_output_dir(out, "baselines.tune", study_name, storage, outputs)
    out.mkdir(parents=True, exist_ok=True)
    config = Config(
        base=args.base,
        storage=storage,
        study_name=study_name,
        sampler=args.sampler,
        seed=args.seed,
        episodes=episodes,
        max_episode_steps=max_steps,
        out=str(out),
        progress=not args.no_progress,
        pruner=args.pruner,
        storage_retry_s=args.storage_retry_s,
    )
    if args.plot_only:
        try:
            return _plot_only(config, out, claim)
        except OutputError as exc:
            say(str(exc))
            return EXIT_OUTPUT_ERROR
    stop = TuneStop()
    with stop.installed():
        try:
            return _run_study(args, args_list, config, n_trials, validation, stop, claim)
        except OutputError as exc:
            say(str(exc))
            return EXIT_OUTPUT_ERROR
        except KeyboardInterrupt:
            print(f"\ninterrupted: {_interrupted_note(config, storage)}; the outputs in {out} may not all be "
                  "updated (each file is whole, old or new): the same command with --n-trials 0 writes them",
                  flush=True)  # fmt: skip
            return 130


def _plot_only(config: Config, out: Path, claim: dict) -> int:
    study = load_existing_study(config)
    record_output_dir(out, claim)
    best = choose_best(study)
    _write_csv(study, out / "trials.csv")
    written = [out / "trials.csv"]
    if best is not None:
        plot_study(study, best, out / f"{config.base}_study.png", config.base)
        written.append(out / f"{config.base}_study.png")
    print(f"study {config.study_name!r}: trials {counts(study)} -> {', '.join(map(str, written))}")
    return 0


def _interrupted_note(config: Config, storage: str) -> str:
    """What the study holds after a stop (read anew: a worker may have added trials)."""
    try:
        with without_waiting(storage):
            held = counts(open_study(config))
    except Exception as exc:  # the stop may have come while the storage was being opened
        return f"the study's storage ({hide_password(storage)}) could not be read: {exc}"
    return f"the study {config.study_name!r} keeps its trials {held}"


def _run_study(
    args, args_list: list[str], config: Config, n_trials: int, validation: int, stop: TuneStop, claim: dict
) -> int:
    started = time.time()
    deadline = None if args.timeout is None or args.timeout <= 0 else started + args.timeout
    study = open_study(config, reached=False)  # a storage that does not answer now is named at once
    record_output_dir(Path(config.out), claim)
    fail_orphaned_trials(study, config.storage)  # the trials of an earlier command's dead workers: retried
    n_existing = len(study.trials)
    if n_existing == 0:
        study.enqueue_trial(default_params(args.base), skip_if_exists=True)
    shares = [n_trials // args.n_workers + (i < n_trials % args.n_workers) for i in range(args.n_workers)]
    lost, died = None, False
    try:
        if args.n_workers == 1:
            run_worker(config, 0, shares[0], deadline, n_existing, stop=stop)
        else:
            arguments = [(config, i, shares[i], deadline, n_existing) for i in range(args.n_workers)]
            codes = run_processes(_spawned_worker, arguments, stop=stop, on_exit=lambda: _reap(study, config),
                                  poll=lambda: _reap(study, config))  # fmt: skip
            if EXIT_STORAGE_UNAVAILABLE in codes:
                raise StorageUnavailable(f"the study storage {hide_password(config.storage)} has not answered for "
                                         f"{config.storage_retry_s:.0f} s (--storage-retry-s)")  # fmt: skip
            stopped = (0, 130, -signal.SIGTERM) if stop.requested else (0,)
            died = any(code not in stopped for code in codes)
    except StorageUnavailable as exc:
        lost = str(exc)
    stop.trials_over = True  # from here a signal stops the outputs at once (each file is whole or as it was)
    if lost is None:
        try:
            study = open_study(config)
        except StorageUnavailable as exc:
            lost = str(exc)
    if lost is not None:
        study = snapshot(config.storage, config.study_name)
    budget = {"n_trials": n_trials, "timeout_s": args.timeout, "n_workers": args.n_workers}
    try:
        path = write_outputs(config, study, args_list, budget, time.time() - started, validation)
    except OutputError as exc:
        say(f"{exc}; the study {config.study_name!r} keeps its trials {counts(study)}, and the outputs written "
            "before are whole (each file old or new): make room, then the same command with --n-trials 0 "
            "writes them")  # fmt: skip
        return EXIT_OUTPUT_ERROR
    best = choose_best(study)
    print(
        f"study {config.study_name!r} ({hide_password(config.storage)}): trials {counts(study)}, "
        f"wall {time.time() - started:.1f} s"
    )
    if best is not None:
        m = best.user_attrs
        print(
            f"best trial {best.number}: return {best.value:.2f}, IAE {m['iae']:.3f} m s, "
            f"failures {m['failures']}/{m['episodes']}, max swing {m['max_swing_deg']:.2f} deg -> {path}"
        )
    if lost is not None:
        say(f"{lost}: stopped; the outputs are those of the {len(study.trials)} trials it listed last; the same "
            "command resumes the study once the storage answers")  # fmt: skip
        return EXIT_STORAGE_UNAVAILABLE
    if stop.requested:
        print("stopped by a signal: the outputs are those of the complete trials; the same command adds trials")
        return 130
    if died:
        say("a worker ended early (above): the outputs are those of the study's finished trials; the same "
            "command adds trials")  # fmt: skip
        return 1
    return 0


def _reap(study, config: Config) -> None:
    """The parent's look at the study while its workers run (each poll, and when one dies): fail
    the trials of dead workers at once, and keep the trial list read for a storage that goes."""
    try:
        with without_waiting(config.storage):
            fail_orphaned_trials(study, config.storage)
    except StorageUnavailable:
        pass  # the workers wait for it


main = quiet_interrupt(main, "the study keeps the trials it recorded")

if __name__ == "__main__":
    sys.exit(main())
