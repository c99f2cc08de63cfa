"""PPO hyperparameter search for residual policies on short budgets, the way RL Zoo does it.

    python -m agents.tune --base dobc-tuned --residual setpoint --out runs/tune_ppo
    python -m agents.tune --out runs/tune_ppo --n-workers 2           # two processes, one study
    python -m agents.tune --storage postgresql://user:pw@host/db --study-name ppo-setpoint ...

Each trial is a `train.py` run (`agents.train.run`, the same code and run directory as a normal
run, in DIR/trials/<number>) of --timesteps steps with the trial's hyperparameters. Its value is the
lowest mean IAE of the deterministic policy on --eval-episodes held-out seeds (EVAL_SEED_BASE + i,
the same at every evaluation and in every trial), divided by the baseline's IAE on the same seeds
(so a value below 1 is a residual that helps). Each evaluation is reported to the median pruner,
which stops trials worse than the median of the earlier ones at the same step. Trial 0 is train.py's
defaults, so the study never reports less than them.

Searched (`SEARCH_SPACE`): learning rate, gamma, GAE lambda, minibatch size, epochs, rollout
length, initial log std, target KL and the agent's rate (--action-repeat). The residual interface,
its scale, the observation extras and the base are fixed per study (options of this command).

Storage and faults: as `baselines.tune` (`baselines.study`): a journal file DIR/study.journal by
default (the same command again resumes the study and adds --n-trials trials), `--storage URL` for
many processes or machines, `--n-workers K` local processes; a trial whose worker died is failed
and retried once (its training starts again from its first step, in the retry's own directory).
Outputs in DIR: trials.csv and best.json (the best trial's train.py options, and the command that
retrains it). Ctrl-C or SIGTERM: the first stops the running trial's training at its checkpoint
(the trial is recorded as failed) and writes the outputs (exit 130), a second stops at once.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import shlex
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from baselines.cli import DefaultsHelpFormatter, StopControl, output_directory, quiet_interrupt
from baselines.study import STORAGE_RETRY_S, output_file, retry_seconds
from uav_payload_env.io import atomic_write_text

__all__ = ["SEARCH_SPACE", "main", "suggest"]

SEARCH_SPACE = {
    "learning_rate": ("log", 1e-5, 1e-3),
    "gamma": ("choice", [0.95, 0.97, 0.98, 0.99, 0.995, 0.999]),
    "gae_lambda": ("choice", [0.9, 0.95, 0.98, 0.99]),
    "batch_size": ("choice", [1024, 2048, 4096, 8192]),
    "n_epochs": ("choice", [3, 5, 10]),
    "n_steps": ("choice", [256, 512, 1024]),
    "log_std_init": ("choice", [-3.0, -2.5, -2.0, -1.5, -1.0, -0.5]),
    "target_kl": ("choice", [0.01, 0.02, 0.05]),
    "action_repeat": ("choice", [1, 2, 5, 10]),
}
DEFAULTS = {  # trial 0: what train.py does without these options (agents.ppo.PPOConfig)
    "learning_rate": 1e-4,
    "gamma": 0.98,
    "gae_lambda": 0.95,
    "batch_size": 4096,
    "n_epochs": 10,
    "n_steps": 512,
    "log_std_init": -1.5,
    "target_kl": 0.02,
    "action_repeat": 5,
}


def suggest(trial) -> dict:
    """The trial's hyperparameters from `SEARCH_SPACE`."""
    params = {}
    for name, spec in SEARCH_SPACE.items():
        if spec[0] == "log":
            params[name] = trial.suggest_float(name, spec[1], spec[2], log=True)
        elif spec[0] == "float":
            params[name] = trial.suggest_float(name, spec[1], spec[2])
        else:
            params[name] = trial.suggest_categorical(name, spec[1])
    return params


def train_options(params: dict) -> list[str]:
    """train.py options for hyperparameters `params`."""
    argv = []
    for name, value in params.items():
        argv += [f"--{name.replace('_', '-')}", repr(value) if isinstance(value, float) else str(value)]
    return argv


@dataclass
class Config:
    base: str
    residual: str
    obs_extras: str
    env: str
    timesteps: int
    eval_freq: int
    eval_episodes: int
    max_episode_steps: int | None
    storage: str
    study_name: str
    seed: int
    out: str
    smoke: bool
    storage_retry_s: float = STORAGE_RETRY_S


def _fixed_options(config: Config) -> list[str]:
    argv = ["--base", config.base, "--residual", config.residual, "--obs-extras", config.obs_extras,
            "--env", config.env, "--timesteps", str(config.timesteps), "--eval-freq", str(config.eval_freq),
            "--checkpoint-freq", str(config.eval_freq), "--eval-episodes", str(config.eval_episodes),
            "--seed", str(config.seed), "--no-progress"]  # fmt: skip
    if config.max_episode_steps is not None:
        argv += ["--max-episode-steps", str(config.max_episode_steps)]
    return argv


SMOKE_OPTIONS = ["--smoke", "--n-envs", "2", "--n-steps", "64", "--batch-size", "64", "--n-epochs", "2"]


def _study_config(config: Config) -> dict:
    keep = ("base", "residual", "obs_extras", "env", "timesteps", "eval_freq", "eval_episodes", "max_episode_steps")
    return {**{k: getattr(config, k) for k in keep}, "search_space": SEARCH_SPACE}


def open_study(config: Config, seed: int | None = None, reached: bool = True):
    """Create or load the study; refuse one made with other fixed settings or another space. `reached`:
    the storage answered this command before (a lost connection is retried, `baselines.study`)."""
    import optuna

    from baselines.study import check_study_config, create_or_load_study

    study = create_or_load_study(
        config.storage,
        retry_s=config.storage_retry_s,
        reached=reached,
        study_name=config.study_name,
        sampler=optuna.samplers.TPESampler(seed=config.seed if seed is None else seed, n_startup_trials=5),
        pruner=optuna.pruners.MedianPruner(n_startup_trials=4, n_warmup_steps=1),
        direction="minimize",
    )
    return check_study_config(study, _study_config(config), config.study_name, config.storage)


class _PruneHook:
    """Reports each evaluation of a trial's run to Optuna (StopControl.on_evaluation)."""

    def __init__(self, trial) -> None:
        self.trial = trial
        self.baseline = None
        self.best = math.inf

    def __call__(self, row: dict, baseline_iae: float | None) -> None:
        import optuna

        self.baseline = baseline_iae or row["iae"]
        value = math.inf if row["failed"] > 0 else row["iae"] / self.baseline
        self.best = min(self.best, value)
        self.trial.report(min(self.best, 1e6), int(row["timesteps"]))
        if self.trial.should_prune():
            raise optuna.TrialPruned


class TrialStopped(Exception):
    """A signal stopped the running trial's training at its checkpoint (the trial is recorded as
    failed: its value is not a whole trial's)."""


def _objective(config: Config, control):
    from agents import train

    def objective(trial) -> float:
        params = suggest(trial)
        out = Path(config.out) / "trials" / f"{trial.number:04d}"
        smoke = SMOKE_OPTIONS if config.smoke else []
        argv = [*_fixed_options(config), *train_options(params), *smoke, "--out", str(out), "--overwrite"]
        trial.set_user_attr("train_options", shlex.join(argv[:-3]))
        parser = train.build_parser()
        args = parser.parse_args(argv)
        hook = _PruneHook(trial)
        control.on_evaluation = hook
        started = time.time()
        code = train.run(parser, args, argv, train.explicit_options(parser, argv), out, control)
        if code == 130 and control.stop_requested:
            raise TrialStopped(f"trial {trial.number} stopped by a signal")
        if code != 0:
            raise RuntimeError(f"trial {trial.number}: train.py exited with {code}")
        if control.stop_requested:  # the signal came as the run finished: the trial is whole, none follows
            trial.study.stop()
        trial.set_user_attr("wall_time_s", round(time.time() - started, 1))
        trial.set_user_attr("baseline_iae", hook.baseline)
        if not math.isfinite(hook.best):
            return 1e6
        return hook.best

    return objective


def run_worker(config: Config, index: int, n_trials: int, n_existing: int) -> bool:
    """Run up to n_trials trials on the study; True when a signal stopped them. SIGINT and SIGTERM
    as in train.py (`baselines.cli.StopControl`): the first, while a trial trains, stops its
    training at the checkpoint and the trial is recorded as failed (TrialStopped); elsewhere, or
    the second, a KeyboardInterrupt (the running trial, if any, recorded as failed). Then the
    retries of trials whose worker is gone (`baselines.study.finish_trials`: a retried trial trains
    from its first step in its own directory). StorageUnavailable when the storage stops answering."""
    from baselines.cli import import_held

    import_held("numba", "torch", "torch._dynamo", "stable_baselines3", "optuna")  # not cut short by a Ctrl-C
    import optuna
    import torch

    from baselines.study import (
        fail_orphaned_trials,
        finish_trials,
        owned,
        quiet_interrupted_trials,
        unavailable_storage_in,
        worker_seed,
    )

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    quiet_interrupted_trials(TrialStopped)
    torch.set_num_threads(1)
    control = _CountingStopControl()
    with control.installed():  # a worker's SIGINT is ignored and stays so: its parent sends SIGTERM
        study = open_study(config, seed=worker_seed(config.seed, index, n_existing))
        objective = owned(_objective(config, control), config.storage)

        def optimize(n: int) -> None:
            reap = lambda study, trial: fail_orphaned_trials(study, config.storage)  # noqa: E731
            study.optimize(objective, n_trials=n, callbacks=[reap])

        try:
            if n_trials > 0:
                optimize(n_trials)
            finish_trials(study, config.storage, optimize, wait=False)
        except TrialStopped:
            return True
        except KeyboardInterrupt:
            if control.signals > 1:  # the second: at once, no outputs
                raise
            return True  # the first, outside learn() (building a trial, between trials): a stop
        except Exception as exc:
            lost = unavailable_storage_in(exc)  # Optuna may raise another error while it handles it
            if lost is not None:
                raise lost from None
            raise
    return False


class _CountingStopControl(StopControl):
    """train.py's StopControl that counts the signals (run_worker: the first one is a stop wherever
    it lands, the second stops at once), and keeps train.py's "resume with" line out of a tuner's
    output (a trial is not resumed by hand)."""

    print_interrupt = False

    def __init__(self) -> None:
        super().__init__()
        self.signals = 0

    def handle_signal(self, signum: int, frame: object) -> None:
        self.signals += 1
        super().handle_signal(signum, frame)


def _spawned_worker(config: Config, index: int, n_trials: int, n_existing: int) -> None:
    from baselines.study import worker_main

    worker_main(run_worker, config, index, n_trials, n_existing)


def write_outputs(config: Config, study) -> Path:
    import optuna

    out = Path(config.out)
    rows = []
    for t in study.get_trials(deepcopy=False):
        rows.append({"number": t.number, "state": t.state.name, "value": t.value, **t.params,
                     "last_step": max(t.intermediate_values) if t.intermediate_values else None,
                     "wall_time_s": t.user_attrs.get("wall_time_s")})  # fmt: skip
    names = ["number", "state", "value", *SEARCH_SPACE, "last_step", "wall_time_s"]
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=names)
    writer.writeheader()
    writer.writerows(rows)
    with output_file(out / "trials.csv"):
        atomic_write_text(out / "trials.csv", text.getvalue())
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    path = out / "best.json"
    if complete:  # each file whole or as it was (a signal may come while they are written)
        best = min(complete, key=lambda t: t.value)
        task = _fixed_options(config)[:8]  # --base, --residual, --obs-extras, --env: the task, not the budget
        if config.max_episode_steps is not None:
            task += ["--max-episode-steps", str(config.max_episode_steps)]
        options = [*task, *train_options(best.params)]
        record = {
            "trial": best.number,
            "value_iae_over_baseline": best.value,
            "params": best.params,
            "retrain": shlex.join(["python", "train.py", *options, "--out", "runs/<name>"]),
            "study": _study_config(config),
            "counts": {s.name: sum(t.state == s for t in study.trials) for s in optuna.trial.TrialState},
        }
        with output_file(path):
            atomic_write_text(path, json.dumps(record, indent=2) + "\n")
    return path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m agents.tune", description=__doc__.split("\n\n")[0],
                                formatter_class=DefaultsHelpFormatter)  # fmt: skip
    p.add_argument(
        "--base",
        default="dobc-tuned",
        choices=("dobc", "reference", "dobc-tuned", "reference-tuned"),
        help="the baseline the residual is trained over (train.py --base)",
    )
    p.add_argument(
        "--residual",
        default="setpoint",
        choices=("torque", "setpoint", "accel"),
        help="where the residual enters the baseline (train.py --residual)",
    )
    p.add_argument("--obs-extras", default="dhat-rate", help="observation extras (train.py --obs-extras)")
    p.add_argument("--env", default="UAVPayloadRandomized-v0", help="registered env id of the trials")
    p.add_argument("--timesteps", type=int, default=300_000, help="steps per trial (agent decisions)")
    p.add_argument("--eval-freq", type=int, default=100_000, help="evaluate (and report to the pruner) this often")
    p.add_argument("--eval-episodes", type=int, default=32, help="held-out seeds per evaluation")
    p.add_argument("--max-episode-steps", type=int, default=None, help="shorter episodes (default: the mission)")
    p.add_argument("--n-trials", type=int, default=20, help="trials this command adds")
    p.add_argument("--seed", type=int, default=0, help="training seed of every trial and the sampler's seed")
    p.add_argument("--out", type=output_directory, default=Path("runs/tune_ppo"), help="study directory")
    p.add_argument(
        "--storage",
        default=None,
        help="Optuna RDB URL, e.g. postgresql://user:pw@host:5432/db (default: a journal file in --out)",
    )
    p.add_argument("--study-name", default=None, help="default: ppo-<base>-<residual>")
    p.add_argument("--n-workers", type=int, default=1, help="local worker processes sharing --n-trials")
    p.add_argument("--storage-retry-s", type=retry_seconds, default=STORAGE_RETRY_S,
                   help="with --storage URL: how long a lost database connection is retried before the command "
                        "stops (writing the outputs of the trials it has read)")  # fmt: skip
    p.add_argument("--smoke", action="store_true",
                   help="tiny trials for the tests (--n-trials still applies): at most 256 steps, 2 evaluation episodes of "
                        "60 steps; every trial runs 2 envs, --n-steps 64, --batch-size 64 and --n-epochs 2, whatever "
                        "it sampled (trials.csv and best.json show the sampled values)")  # fmt: skip
    return p


class _OptionError(Exception):
    pass


class _CheckingParser(argparse.ArgumentParser):
    """train.py's parser, raising its errors instead of exiting with its usage."""

    def error(self, message):
        raise _OptionError(message)


def _check_trial_options(config: Config) -> None:
    """The settings every trial passes to train.py, checked by train.py's own checks with its defaults
    for the tuned hyperparameters; SystemExit naming the bad option."""
    from agents import train

    smoke = SMOKE_OPTIONS if config.smoke else []
    argv = [*_fixed_options(config), *train_options(DEFAULTS), *smoke, "--out", str(Path(config.out) / "trials" / "x")]
    parser = train.build_parser()
    parser.__class__ = _CheckingParser
    try:
        args = parser.parse_args(argv)
        train.check_args(parser, train._fresh_args(args))
    except _OptionError as exc:
        raise SystemExit(f"python -m agents.tune: error: {exc}") from None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.n_trials < 0 or args.n_workers < 1 or args.timesteps < 1 or args.eval_episodes < 1:
        parser.error("--n-trials must be >= 0; --n-workers, --timesteps and --eval-episodes >= 1")
    if args.smoke:
        args.timesteps, args.eval_freq = min(args.timesteps, 256), min(args.eval_freq, 128)
        args.eval_episodes = min(args.eval_episodes, 2)
        args.max_episode_steps = 60 if args.max_episode_steps is None else args.max_episode_steps  # 0 is refused
    if not 0 <= args.seed < 2**32:
        parser.error(f"--seed must be in [0, 2**32), got {args.seed}")
    if args.study_name == "":
        parser.error("--study-name must not be empty (leave it out for the default)")
    if args.out.exists() and not args.out.is_dir():
        raise SystemExit(f"--out {args.out} exists and is not a directory")
    config = Config(
        base=args.base, residual=args.residual, obs_extras=args.obs_extras, env=args.env, timesteps=args.timesteps,
        eval_freq=args.eval_freq, eval_episodes=args.eval_episodes, max_episode_steps=args.max_episode_steps,
        storage=args.storage or f"journal:{args.out / 'study.journal'}",
        study_name=args.study_name or f"ppo-{args.base}-{args.residual}", seed=args.seed, out=str(args.out),
        smoke=args.smoke, storage_retry_s=args.storage_retry_s,
    )  # fmt: skip
    _check_trial_options(config)  # before the study records these settings
    from baselines.study import EXIT_OUTPUT_ERROR, OutputError, check_output_dir, say

    # The trials' run directories are named by their number in the study: another study's trial
    # 0 would retrain and replace this one's (train.py --overwrite), so one directory, one study.
    claim = check_output_dir(args.out, "agents.tune", config.study_name, config.storage,
                             ("trials.csv", "best.json", "trials"))  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        return _run_study(args, config, claim)
    except OutputError as exc:
        say(str(exc))
        return EXIT_OUTPUT_ERROR
    except KeyboardInterrupt:
        print(f"\ninterrupted: the study {config.study_name!r} keeps its trials; the outputs in {args.out} may "
              "not all be updated (each file is whole, old or new): the same command with --n-trials 0 writes "
              "them", flush=True)  # fmt: skip
        return 130


def _run_study(args, config: Config, claim: dict) -> int:
    import optuna

    from baselines.study import (
        EXIT_OUTPUT_ERROR,
        EXIT_STORAGE_UNAVAILABLE,
        OutputError,
        StorageUnavailable,
        TuneStop,
        counts,
        fail_orphaned_trials,
        hide_password,
        record_output_dir,
        run_processes,
        say,
        snapshot,
        without_waiting,
    )

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    started = time.time()
    study = open_study(config, reached=False)  # a storage that does not answer now is named at once
    record_output_dir(args.out, claim)
    fail_orphaned_trials(study, config.storage)  # the trials of an earlier command's dead workers: retried
    n_existing = len(study.trials)
    if n_existing == 0:
        study.enqueue_trial(DEFAULTS, skip_if_exists=True)
    shares = [args.n_trials // args.n_workers + (i < args.n_trials % args.n_workers) for i in range(args.n_workers)]
    stop = TuneStop()
    lost, died, stopped = None, False, False

    def reap() -> None:  # the parent's look while its workers run: dead workers' trials failed at once
        try:
            with without_waiting(config.storage):
                fail_orphaned_trials(study, config.storage)
        except StorageUnavailable:
            pass  # the workers wait for it

    try:
        if args.n_workers == 1:
            stopped = run_worker(config, 0, shares[0], n_existing)  # its own handler while trials run
        else:
            with stop.installed():  # forwards signals to the workers
                arguments = [(config, i, shares[i], n_existing) for i in range(args.n_workers)]
                codes = run_processes(_spawned_worker, arguments, stop=stop, on_exit=reap, poll=reap)
            if EXIT_STORAGE_UNAVAILABLE in codes:
                raise StorageUnavailable(f"the study storage {hide_password(config.storage)} has not answered for "
                                         f"{config.storage_retry_s:.0f} s (--storage-retry-s)")  # fmt: skip
            stopped = stop.requested
            died = any(code not in ((0, 130, -signal.SIGTERM) if stopped else (0,)) for code in codes)
    except StorageUnavailable as exc:
        lost = str(exc)
    stop.trials_over = True  # a signal while the outputs are written: KeyboardInterrupt at once
    with stop.installed():
        if lost is None:
            try:
                study = open_study(config)
            except StorageUnavailable as exc:
                lost = str(exc)
        if lost is not None:
            study = snapshot(config.storage, config.study_name)
        try:
            path = write_outputs(config, study)
        except OutputError as exc:
            say(f"{exc}; the study {config.study_name!r} keeps its trials {counts(study)}, and the outputs written "
                "before are whole (each file old or new): make room, then the same command with --n-trials 0 "
                "writes them")  # fmt: skip
            return EXIT_OUTPUT_ERROR
    written = f" -> {path}" if path.exists() else " (no complete trial: no best.json)"
    print(f"study {config.study_name!r}: trials {counts(study)}, wall {time.time() - started:.1f} s{written}")
    if path.exists():
        best = json.loads(path.read_text())
        print(
            f"best trial {best['trial']}: IAE / baseline {best['value_iae_over_baseline']:.4f}; retrain: {best['retrain']}"
        )
    if lost is not None:
        say(f"{lost}: stopped; the outputs are those of the {len(study.trials)} trials it listed last; the same "
            "command resumes the study once the storage answers")  # fmt: skip
        return EXIT_STORAGE_UNAVAILABLE
    if stopped:
        print("stopped by a signal: the stopped trial is recorded as failed; the outputs are those of the "
              "complete trials; the same command adds trials")  # fmt: skip
        return 130
    if died:
        say("a worker ended early (above): the outputs are those of the study's finished trials; the same "
            "command adds trials")  # fmt: skip
        return 1
    return 0


main = quiet_interrupt(main, "the study keeps the trials it recorded")

if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
