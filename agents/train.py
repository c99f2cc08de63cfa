"""Train a residual policy (PPO or SAC) on top of a baseline controller, or a policy from scratch.

    python train.py --seed 0 --out runs/residual_dobc_tuned_s0      # from a checkout
    python -m agents.train --seed 0 --out runs/residual_dobc_tuned_s0  # from an installed package
    uav-train --seed 0 --out runs/residual_dobc_tuned_s0               # the console script

The defaults are the shipped residual's: PPO over the tuned DOBC (`--base dobc-tuned`), a
setpoint residual (`--residual setpoint`: the position and velocity the baseline tracks, shifted
by up to 0.1 m and 0.1 m/s) held for 5 control steps (`--action-repeat 5`: the agent acts at
20 Hz), the observer's estimate and its rate in the observation (`--obs-extras dhat-rate`), the
residual starting at exactly zero, 400,000 agent steps (2,000,000 control steps), and the best
checkpoint chosen on 64 fixed held-out seeds. `--warm-start pd` behaviour-clones a PD torque
residual prior first (`agents.warmstart`). `python -m agents.tune` searches PPO's
hyperparameters. Why these choices: docs/training.md.

The run directory is described in `agents.training`. An existing run is never overwritten without
--overwrite. Ctrl-C (SIGINT) or SIGTERM stops the run at its last checkpoint and prints the
command that resumes it; `--resume` continues with exactly the recorded settings (an explicit
option that contradicts the record is refused). A run killed before its first checkpoint is
started again from the beginning by the same command. See docs/training.md.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import platform
import shlex
import sys
from pathlib import Path

from baselines.cli import CompileWatch, DefaultsHelpFormatter, StopControl, invoked_as, output_directory, thread_count
from baselines.rundir import (
    EXIT_OUTPUT_ERROR,
    MAX_RECORD_BYTES,
    OutputError,
    RunLock,
    RunLockedError,
    check_writable,
    output_file,
    read_json_file,
)

# Agent steps (decisions: x --action-repeat control steps) by algorithm, for a residual and for
# a policy from scratch (--base none).
DEFAULT_TIMESTEPS = {
    ("ppo", False): 400_000,
    ("sac", False): 300_000,
    ("ppo", True): 10_000_000,
    ("sac", True): 1_000_000,
}
MAX_TRAIN_SEED = 100_000
BASES = ("dobc", "reference", "dobc-tuned", "reference-tuned", "none")  # baselines.policy.BASES, less the oracle
OBS_EXTRAS = ("none", "dhat", "base", "both", "dhat-rate")
# Options that say how to run, not what is trained: not part of the run record's identity.
OPERATIONAL = {"out", "resume", "overwrite", "no_progress", "threads", "env_threads"}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=invoked_as("train.py", "agents.train", "uav-train"),
        description="Train a residual policy (PPO or SAC) over a baseline, or a policy from scratch (--base none).",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--base", choices=BASES, default="dobc-tuned", help="baseline under the residual")
    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo", help="RL algorithm (docs/training.md)")
    p.add_argument("--env", default=None,
                   help="registered environment id, or a mixture of them (agents.tasks.TASKS: all-tasks, hover, "
                        "the paper's mission and the figure-eight in winds to 8 m/s; all-conditions, those and the "
                        "registered missions as registered), to train on (default: "
                        "UAVPayloadRandomized-v0 for a residual, all-tasks for --base none)")  # fmt: skip
    p.add_argument("--action-mode", choices=("inputs", "rates", "attitude"), default=None,
                   help="--base none: what the agent commands, the paper's thrust and Euler-angle torques (inputs), "
                        "collective thrust and body rates through the environment's rate loop (rates), or thrust, "
                        "roll, pitch and yaw rate through its attitude and rate loops (attitude; default)")  # fmt: skip
    p.add_argument("--reward", choices=("tracking", "bounded"), default=None,
                   help="the environment's reward: tracking (its linear cost and termination penalty; default for "
                        "a residual) or bounded (1 - tanh(|e| / --reward-scale) less small swing and effort costs, "
                        "no termination penalty; default for --base none)")  # fmt: skip
    p.add_argument("--reward-scale", type=float, default=None,
                   help="the bounded reward's position scale sigma [m] (default: 0.1 for a residual, whose "
                        "errors are centimetres, 0.5 for --base none)")  # fmt: skip
    p.add_argument("--agent-view", default=None,
                   help="--base none: the extras of the agent's observation (uav_payload_env.wrappers.AgentView, "
                        "comma-separated: rotation, body_rates, body_velocity; 'none': no extras; default: "
                        "rotation,body_rates); the absolute position is left out")  # fmt: skip
    p.add_argument(
        "--action-history",
        type=int,
        default=None,
        help="--base none: earlier actions in the agent's observation, 0-32 (default 0)",
    )
    p.add_argument("--timesteps", type=int, default=None,
                   help="total agent steps (decisions; each is --action-repeat control steps), rounded up to whole "
                        "rollouts (default: 400,000 for ppo, 300,000 for sac; from scratch 10M and 400,000)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help=f"training seed, 0 <= seed < {MAX_TRAIN_SEED}")
    p.add_argument("--out", type=output_directory, required=True, help="run directory")
    p.add_argument("--n-envs", type=int, default=None, help="parallel environments (default: algorithm config)")
    p.add_argument("--residual-scale", type=float, default=0.1, help="residual authority, fraction per channel")
    p.add_argument("--residual", choices=("torque", "setpoint", "accel"), default=None,
                   help="where the residual enters the baseline (agents.residual): its input, the position "
                        "and velocity setpoint it tracks, or its reference acceleration (default: setpoint)")  # fmt: skip
    p.add_argument("--setpoint-scale", type=float, default=0.1,
                   help="setpoint residual: m of position (and m/s of velocity) shift per action unit")  # fmt: skip
    p.add_argument("--accel-scale", type=float, default=1.0,
                   help="accel residual: m/s^2 of reference acceleration per action unit")  # fmt: skip
    p.add_argument("--action-repeat", type=int, default=None,
                   help="control steps each action is held for (the agent acts at 1/k of the control rate; "
                        "default: 5 for a residual, 1 for --base none)")  # fmt: skip
    p.add_argument("--residual-penalty", type=float, default=0.0,
                   help="c: c ||a||^2 per control step off the agent's reward (not the env's return)")  # fmt: skip
    p.add_argument("--residual-rate-penalty", type=float, default=0.0,
                   help="c: c ||a_k - a_(k-1)||^2 per agent step off the agent's reward (smoothness)")  # fmt: skip
    p.add_argument("--obs-extras", choices=OBS_EXTRAS, default="dhat-rate",
                   help="append the observer's d_hat, its rate (dhat-rate: both) and/or the base command")  # fmt: skip
    p.add_argument("--warm-start", choices=("pd", "none"), default=None,
                   help="pd: behaviour-clone the PD residual prior, then warm up the critic (default: none, "
                        "the residual starts at zero)")  # fmt: skip
    p.add_argument("--prior-kp", type=float, default=1.5, help="PD prior: action units per m of position error")
    p.add_argument("--prior-kd", type=float, default=1.5, help="PD prior: action units per m/s of velocity error")
    p.add_argument("--bc-steps", type=int, default=128_000, help="environment steps of prior rollouts to clone")
    p.add_argument("--critic-warmup", type=int, default=100_000, help="steps with the actor frozen after cloning")
    p.add_argument("--learning-rate", type=float, default=None, help="learning rate (default: config)")
    p.add_argument("--log-std-init", type=float, default=None, help="initial log std of the policy (default: config)")
    p.add_argument("--gamma", type=float, default=None, help="discount factor (default: config)")
    p.add_argument("--gae-lambda", type=float, default=None, help="PPO: GAE lambda (default: config)")
    p.add_argument("--n-epochs", type=int, default=None, help="PPO: epochs per rollout (default: config)")
    p.add_argument("--target-kl", type=float, default=None, help="PPO: early-stopping KL (default: config)")
    p.add_argument("--n-steps", type=int, default=None, help="rollout length per environment (default: config)")
    p.add_argument("--batch-size", type=int, default=None, help="PPO minibatch size (default: config)")
    p.add_argument("--net-arch", type=str, default=None, help="hidden layers, e.g. 64,64 (default: config)")
    p.add_argument("--eval-freq", type=int, default=None,
                   help="evaluate every this many steps (rounded to whole checkpoint chunks; default 50,000; "
                        "for --base none 1,000,000 with ppo, 100,000 with sac)")  # fmt: skip
    p.add_argument("--eval-episodes", type=int, default=64,
                   help="held-out evaluation episodes (seeds 1,000,000 + i, the same at every evaluation)")  # fmt: skip
    p.add_argument("--checkpoint-freq", type=int, default=None,
                   help="checkpoint every this many steps (rounded to whole rollouts; default 50,000; for --base "
                        "none 1,000,000 with ppo, 100,000 with sac: SB3 restarts the episodes at every chunk, which "
                        "must hold several of them)")  # fmt: skip
    p.add_argument(
        "--max-episode-steps",
        type=int,
        default=None,
        help="end episodes after this many control steps, or at the end of the mission if that comes first (default: the mission's end)",
    )
    p.add_argument("--termination-penalty", type=float, default=None,
                   help="reward weight of a termination (default: the environment's, 100); a policy from scratch "
                        "needs more, or ending an episode early is cheaper than flying it (docs/training.md)")  # fmt: skip
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 keeps runs reproducible)")
    p.add_argument("--env-threads", type=thread_count, default="adaptive",
                   help="numba threads of the vector envs: 'adaptive' (one or all, whichever its timings find "
                        "faster: uav_payload_env.thread_choice), 'auto' (one thread below 65,536 envs, see "
                        "uav_payload_env.vector_env.select_num_threads) or a count; episodes are identical either way")  # fmt: skip
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run in --out")
    p.add_argument("--smoke", action="store_true",
                   help="tiny run for tests: seconds, every artefact (2 envs; caps --eval-freq at 512, "
                        "--checkpoint-freq at 256, --eval-episodes at 2, --bc-steps at 256, --critic-warmup at "
                        "128; --timesteps 512 and --max-episode-steps 100 unless given)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def explicit_options(parser: argparse.ArgumentParser, argv: list[str]) -> set[str]:
    """The destinations of the options given on the command line (not left at their defaults)."""
    probe = copy.deepcopy(parser)
    for action in probe._actions:
        action.default = argparse.SUPPRESS
    return set(vars(probe.parse_args(argv)))


def apply_smoke(args) -> None:
    args.timesteps = 512 if args.timesteps is None else args.timesteps  # an explicit 0 is refused, not replaced
    args.eval_freq = 512 if args.eval_freq is None else min(args.eval_freq, 512)
    args.checkpoint_freq = 256 if args.checkpoint_freq is None else min(args.checkpoint_freq, 256)
    args.eval_episodes = min(args.eval_episodes, 2)
    args.max_episode_steps = 100 if args.max_episode_steps is None else args.max_episode_steps
    args.bc_steps = min(args.bc_steps, 256)
    args.critic_warmup = min(args.critic_warmup, 128)


# Options that act only in some runs: (option, does it act in this run?, what it needs).
_CONDITIONAL_OPTIONS = (
    ("residual_scale", lambda a: a.base != "none" and a.residual == "torque", "--residual torque and a --base"),
    ("setpoint_scale", lambda a: a.residual == "setpoint", "--residual setpoint"),
    ("accel_scale", lambda a: a.residual == "accel", "--residual accel"),
    ("prior_kp", lambda a: a.warm_start == "pd", "--warm-start pd"),
    ("prior_kd", lambda a: a.warm_start == "pd", "--warm-start pd"),
    ("bc_steps", lambda a: a.warm_start == "pd", "--warm-start pd"),
)


def check_relevant(parser: argparse.ArgumentParser, args, explicit: set[str]) -> None:
    """Refuse an option given on the command line that this run would not use (it would be
    recorded in the run's record and do nothing): --residual-scale of a setpoint residual,
    --prior-kp without the warm start, ..."""
    for name, acts, needs in _CONDITIONAL_OPTIONS:
        if name in explicit and not acts(args):
            parser.error(f"--{name.replace('_', '-')} acts only with {needs}; this run would record it and not use it")


def check_args(parser: argparse.ArgumentParser, args) -> None:
    import gymnasium as gym

    import uav_payload_env
    from agents.tasks import TASKS

    scratch = args.base == "none"
    if args.env is None:
        args.env = "all-tasks" if scratch else "UAVPayloadRandomized-v0"
    available = ", ".join([*sorted(TASKS), *sorted(uav_payload_env.ENV_IDS)])
    if args.env not in uav_payload_env.ENV_IDS and args.env not in TASKS:
        if args.env in gym.registry:
            parser.error(f"--env {args.env!r} is a Gymnasium environment but not one of this project's; "
                         f"available: {available}")  # fmt: skip
        parser.error(f"--env {args.env!r} is neither a registered id nor a mixture; available: {available}")
    parts = _task_size(args.env)
    if args.smoke:
        args.eval_episodes = max(args.eval_episodes, parts)
    for name in ("n_envs", "eval_episodes"):
        value = getattr(args, name)
        if value is not None and value < parts:
            parser.error(f"--{name.replace('_', '-')} {value} is fewer than the {parts} parts of --env {args.env}")
    for name, value in (("action_mode", args.action_mode), ("agent_view", args.agent_view),
                        ("action_history", args.action_history)):  # fmt: skip
        if value not in (None, "inputs") and not scratch:  # a resumed residual's record holds "inputs"
            parser.error(f"--{name.replace('_', '-')} is for a policy without a controller (--base none); a "
                         "residual acts through its base and sees the observation with its extras")  # fmt: skip
    if args.action_mode is None:
        args.action_mode = "attitude" if scratch else "inputs"
    if args.reward is None:
        args.reward = "bounded" if scratch else "tracking"
    if args.reward_scale is None and args.reward == "bounded":
        args.reward_scale = 0.5 if scratch else 0.1
    if args.reward_scale is not None and (args.reward != "bounded" or not 0 < args.reward_scale <= 10):
        parser.error(f"--reward-scale must be in (0, 10] m and needs --reward bounded, got {args.reward_scale}")
    if scratch:
        from uav_payload_env.observation import AGENT_VIEW_DEFAULT, check_agent_view

        extras = AGENT_VIEW_DEFAULT if args.agent_view is None else args.agent_view
        if isinstance(extras, str):
            extras = () if extras.strip() == "none" else tuple(e.strip() for e in extras.split(",") if e.strip())
        try:
            args.agent_view = ",".join(check_agent_view(extras)) or "none"
        except ValueError as exc:
            parser.error(f"--agent-view: {exc}")
        args.action_history = 0 if args.action_history is None else args.action_history
        if not 0 <= args.action_history <= 32:
            parser.error(f"--action-history must be in [0, 32], got {args.action_history}")
    if args.residual is None:
        args.residual = "torque" if args.base == "none" or args.warm_start == "pd" else "setpoint"
    if args.action_repeat is None:
        args.action_repeat = 1 if args.base == "none" or args.warm_start == "pd" else 5
    for name in ("timesteps", "eval_freq", "eval_episodes", "checkpoint_freq", "threads", "n_envs", "n_steps",
                 "batch_size", "max_episode_steps", "bc_steps", "n_epochs", "setpoint_scale", "accel_scale",
                 "action_repeat", "target_kl"):  # fmt: skip
        value = getattr(args, name)
        if value is not None and value <= 0:
            parser.error(f"--{name.replace('_', '-')} must be positive, got {value}")
    if args.n_envs is not None and args.n_envs > 4096:
        parser.error(f"--n-envs must be at most 4096, got {args.n_envs}")
    if not 0 <= args.seed < MAX_TRAIN_SEED:
        parser.error(f"--seed must be in [0, {MAX_TRAIN_SEED}), got {args.seed}")
    if not (0 < args.residual_scale <= 1) or not math.isfinite(args.residual_scale):
        parser.error(f"--residual-scale must be in (0, 1], got {args.residual_scale}")
    if args.learning_rate is not None and not (0 < args.learning_rate < 1):
        parser.error(f"--learning-rate must be in (0, 1), got {args.learning_rate}")
    for name in ("setpoint_scale", "accel_scale", "target_kl"):
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            parser.error(f"--{name.replace('_', '-')} must be finite, got {value}")
    if args.action_repeat > 100:
        parser.error(f"--action-repeat must be at most 100, got {args.action_repeat}")
    for name in ("residual_penalty", "residual_rate_penalty"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value >= 0):
            parser.error(f"--{name.replace('_', '-')} must be finite and >= 0, got {value}")
    if args.termination_penalty is not None and not (0 <= args.termination_penalty < 1e7):
        parser.error(f"--termination-penalty must be in [0, 1e7), got {args.termination_penalty}")
    if args.gae_lambda is not None and not (0 < args.gae_lambda <= 1):
        parser.error(f"--gae-lambda must be in (0, 1], got {args.gae_lambda}")
    if args.algo == "sac" and any(getattr(args, n) is not None for n in ("gae_lambda", "n_epochs", "target_kl")):
        parser.error("--gae-lambda, --n-epochs and --target-kl are PPO options")
    if args.base == "none" and args.residual != "torque":
        parser.error(f"--residual {args.residual} needs a baseline (--base none commands the UAV directly)")
    if args.gamma is not None and not (0 < args.gamma < 1):
        parser.error(f"--gamma must be in (0, 1), got {args.gamma}")
    if args.log_std_init is not None and not math.isfinite(args.log_std_init):
        parser.error(f"--log-std-init must be finite, got {args.log_std_init}")
    if args.net_arch is not None:
        try:
            layers = [int(v) for v in args.net_arch.split(",")]
        except ValueError:
            parser.error(f"--net-arch must be comma-separated integers, got {args.net_arch!r}")
        if not layers or any(v <= 0 for v in layers):
            parser.error(f"--net-arch must be positive layer sizes, got {args.net_arch!r}")
    if args.resume and args.overwrite:
        parser.error("--resume and --overwrite exclude each other")
    if args.warm_start is None:
        args.warm_start = "none"
    if args.warm_start == "pd" and (args.algo != "ppo" or args.base == "none" or args.residual != "torque"):
        parser.error(
            "--warm-start pd needs --algo ppo, a baseline and --residual torque (the prior is a torque residual)"
        )
    for name in ("prior_kp", "prior_kd"):
        value = getattr(args, name)
        if not math.isfinite(value) or value < 0:
            parser.error(f"--{name.replace('_', '-')} must be finite and >= 0, got {value}")
    if args.critic_warmup < 0:
        parser.error(f"--critic-warmup must be >= 0, got {args.critic_warmup}")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out} exists and is not a directory")
    from agents.limits import MAX_ACCEL_SCALE, MAX_SETPOINT_SCALE
    from agents.model_io import MAX_LAYERS, ModelLoadError, _check_network_size

    for name, upper in (("setpoint_scale", MAX_SETPOINT_SCALE), ("accel_scale", MAX_ACCEL_SCALE)):
        value = getattr(args, name)
        if value is not None and not 0 < value <= upper:
            parser.error(f"--{name.replace('_', '-')} must be in (0, {upper:g}], got {value}")
    config = algo_config(args)
    if len(config.net_arch) > MAX_LAYERS:
        parser.error(f"--net-arch has {len(config.net_arch)} layers, more than {MAX_LAYERS}")
    try:  # a network the loaders would refuse (and memory a run could not get) is refused first
        _check_network_size(args.algo, list(config.net_arch), 64, 6)
    except ModelLoadError as exc:
        parser.error(f"--net-arch: {exc}")
    if args.algo == "ppo" and config.n_steps * config.n_envs > MAX_ROLLOUT:
        parser.error(f"--n-steps x --n-envs = {config.n_steps * config.n_envs:,} samples per rollout, more than "
                     f"{MAX_ROLLOUT:,}")  # fmt: skip
    if args.algo == "ppo":  # what SB3's PPO asserts (advantages are normalized over each minibatch)
        if config.n_steps * config.n_envs < 2:
            parser.error(f"--n-steps x --n-envs must be at least 2 (PPO's rollout), got {config.n_steps} x "
                         f"{config.n_envs}")  # fmt: skip
        if config.batch_size < 2:
            parser.error(f"--batch-size must be at least 2 for PPO, got {config.batch_size}")


def _task_size(env: str | None) -> int:
    """The parts of a training task (1 for a registered id)."""
    from agents.tasks import TASKS

    return len(TASKS[env]) if env in TASKS else 1


def algo_config(args):
    """The algorithm's hyperparameters: its defaults, with the command line's overrides."""
    from agents.ppo import PPOConfig
    from agents.sac import SACConfig

    config = SACConfig.from_scratch() if args.base == "none" else SACConfig()
    if args.algo == "ppo":
        if args.base == "none":
            config = PPOConfig.from_scratch()
        else:
            config = PPOConfig.warm_started() if args.warm_start == "pd" else PPOConfig()
    if args.smoke and args.algo == "ppo":
        config.n_envs, config.n_steps, config.batch_size, config.n_epochs = 2, 64, 64, 2
    if args.smoke and args.algo == "sac":
        config.n_envs, config.batch_size, config.learning_starts, config.buffer_size = 2, 32, 64, 10_000
    if args.smoke:  # a row of every part of a mixture
        config.n_envs = max(config.n_envs, _task_size(args.env))
    for name in ("n_envs", "n_steps", "batch_size", "learning_rate", "log_std_init", "gamma", "gae_lambda",
                 "n_epochs", "target_kl"):  # fmt: skip
        if getattr(args, name) is not None:
            setattr(config, name, getattr(args, name))
    if args.net_arch is not None:
        config.net_arch = [int(v) for v in args.net_arch.split(",")]
    return config


def config_from_record(parser, record: dict, path: Path):
    from agents.model_io import ModelLoadError, config_from_values

    try:
        return config_from_values(record["args"]["algo"], record.get("hyperparameters"), f"{path}: hyperparameters")
    except ModelLoadError as exc:
        parser.error(str(exc))


def _valid_recorded(action, value) -> bool:
    """Whether a recorded value could have come from this option (type, choices, None default)."""
    if value is None:
        return action.default is None
    if isinstance(action, argparse._StoreTrueAction):
        return isinstance(value, bool)
    if action.choices is not None:
        return value in action.choices
    if action.type is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if action.type is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    return isinstance(value, str)


def restore_args(parser, args, explicit: set[str], record: dict):
    """The recorded arguments, with the operational options of this command; refuses contradictions."""
    saved, hyper = record["args"], record.get("hyperparameters") or {}
    for action in parser._actions:
        if action.dest in OPERATIONAL or action.dest == "help":
            continue
        if action.dest not in saved:
            parser.error(f"--resume: the run record has no {action.dest!r}; it was not written by this train.py")
        if not _valid_recorded(action, saved[action.dest]):
            parser.error(f"--resume: the run record's {action.dest} = {saved[action.dest]!r} is not a valid value "
                         f"of {action.option_strings[0]}; the record was edited or corrupted")  # fmt: skip
    for name in sorted(explicit - OPERATIONAL):
        value = getattr(args, name)
        value = str(value) if isinstance(value, Path) else value
        recorded = saved.get(name)
        if recorded is None and name in hyper:  # left to the algorithm's default, which the record holds
            recorded = hyper[name]
            value = [int(v) for v in value.split(",")] if name == "net_arch" and isinstance(value, str) else value
        if recorded != value:
            parser.error(f"--resume: --{name.replace('_', '-')} {value!r} contradicts the run's recorded "
                         f"{recorded!r}; drop the option to resume with the recorded settings")  # fmt: skip
    restored = argparse.Namespace(**{k: v for k, v in saved.items() if k not in OPERATIONAL})
    for name in OPERATIONAL:
        setattr(restored, name, getattr(args, name))
    return restored


def run_record(args, config, trainer, command: str) -> dict:
    from agents.training import agent_view_of, env_options_of, versions

    return {
        "command": command,
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k not in OPERATIONAL},
        "algo": args.algo,
        "hyperparameters": config.to_dict(),
        "residual": trainer.residual_kwargs(),
        "env_options": env_options_of(args),
        "agent_view": agent_view_of(args),
        "schedule": trainer.schedule.to_dict(),
        "seeds": {
            "torch_and_sb3_construction": args.seed,
            "chunks": "agents.training.chunk_seed(seed, k): random generators and training environments of chunk k",
            "evaluation": trainer.eval_seeds,
        },
        "versions": versions(),
        "platform": platform.platform(),
        "torch_threads": args.threads,  # free on --resume, but torch's arithmetic depends on it
    }


MAX_ROLLOUT = 2**22  # samples per PPO rollout (the default: 16 x 512); its buffer takes about 1 GB at that
FINISHED_RUN_FILES = ("model.zip", "vecnormalize.npz", "result.json")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    out: Path = args.out
    # The handler first: a signal during the imports below ends in the "interrupted" message too.
    control = StopControl()
    with control.installed():
        try:
            with control.deferred():
                explicit = explicit_options(parser, argv)
                if out.exists() and not out.is_dir():
                    parser.error(f"--out {out} exists and is not a directory")
                if args.resume and args.overwrite:  # before --overwrite makes run() skip the record
                    parser.error("--resume and --overwrite exclude each other")
                if args.resume and not out.exists():  # before the lock creates it
                    parser.error(f"--resume: {out} does not exist (no run to resume)")
                try:  # a directory that cannot be written is refused before torch loads
                    check_writable(out, ("checkpoints", "best"))
                except OutputError as exc:
                    return _refused(exc, args.resume)
                if not args.resume:  # refuse bad options before anything is created
                    fresh = _fresh_args(copy.copy(args))
                    check_args(parser, fresh)
                    check_relevant(parser, fresh, explicit)  # with the residual check_args resolved
            try:
                with output_file(out / ".lock"):
                    lock = RunLock(out, "run directory")
            except RunLockedError as exc:
                parser.error(str(exc))
            except OutputError as exc:  # a full disk has no room for the lock's pid
                return _refused(exc, args.resume)
            try:
                return run(parser, args, argv, explicit, out, control)
            except OutputError as exc:
                print(output_error_message(out, exc), file=sys.stderr, flush=True)
                return EXIT_OUTPUT_ERROR
            finally:
                lock.release()
        except KeyboardInterrupt:
            print(interrupted_message(out), flush=True)
            return 130


def _refused(exc: OutputError, resume: bool) -> int:
    """The line and exit status of a run directory that cannot be written, found before any work."""
    other = "" if resume else " or choose another --out"
    print(f"{exc}; nothing was done: {exc.remedy}{other}, then run the command again", file=sys.stderr, flush=True)
    return EXIT_OUTPUT_ERROR


def _fresh_args(args):
    if args.smoke:
        apply_smoke(args)
    scratch = args.base == "none"
    if args.timesteps is None:
        args.timesteps = DEFAULT_TIMESTEPS[args.algo, scratch]
    for name in ("eval_freq", "checkpoint_freq"):
        if getattr(args, name) is None:
            setattr(args, name, (1_000_000 if args.algo == "ppo" else 100_000) if scratch else 50_000)
    return args


def _last_checkpoint(out: Path) -> dict | None:
    from agents.training import read_checkpoint_state

    try:
        return read_checkpoint_state(out)
    except ValueError:
        return None


def _resume_command(out: Path) -> str:
    return shlex.join([*invoked_as("train.py", "agents.train", "uav-train").split(), "--resume", "--out", str(out)])


def interrupted_message(out: Path) -> str:
    saved = _last_checkpoint(out)
    if saved is None:
        return "\ninterrupted before the first checkpoint; rerun the same command to start again"
    return f"\ninterrupted; checkpoint at step {saved['timesteps']:,d}: resume with: {_resume_command(out)}"


def output_error_message(out: Path, exc: OutputError) -> str:
    """The line of a write that failed mid-run: the file and the reason, the checkpoint the run
    keeps (every file is old or new: the writes are atomic) and the command that continues."""
    saved = _last_checkpoint(out)
    if saved is None:
        return f"{exc}; no checkpoint was written: {exc.remedy}, then rerun the same command to start again"
    return (f"{exc}; the run keeps its checkpoint at step {saved['timesteps']:,d} (each file old or new): "
            f"{exc.remedy}, then resume with: {_resume_command(out)}")  # fmt: skip


def run(parser, args, argv, explicit, out: Path, control) -> int:
    """The run in the locked directory `out`: fresh, restarted, or resumed from its checkpoint."""
    from agents.model_io import ModelLoadError
    from agents.normalization import NormalizationError
    from agents.training import (
        RUN_FILES,
        Trainer,
        TrainingInterrupted,
        read_checkpoint_state,
        remove_run,
        write_json,
    )
    from baselines.rundir import clean_temporary_files, recover_units

    for folder in (out, out / "checkpoints", out / "best"):
        for line in recover_units(folder) + [f"removed {n}" for n in clean_temporary_files(folder)]:
            print(f"[recover] {line}", flush=True)
    record_path = out / "config.json"
    try:
        state = None if args.overwrite else read_checkpoint_state(out)
        record = (
            read_json_file(record_path, MAX_RECORD_BYTES, "run record")
            if record_path.exists() and not args.overwrite
            else None
        )
    except ValueError as exc:
        parser.error(f"{out}: {exc}")
    if record is not None and not (isinstance(record, dict) and isinstance(record.get("args"), dict)):
        parser.error(f"{record_path} is not a train.py run record; rerun with --overwrite")
    finished = [n for n in FINISHED_RUN_FILES if (out / n).exists()]
    if state is None and finished and not args.overwrite:
        parser.error(f"{out} holds a finished run or model files ({', '.join(finished)}) but no checkpoint to "
                     "resume from; pass --overwrite to replace them or choose another --out")  # fmt: skip
    foreign = [n for n in RUN_FILES if (out / n).exists()] if record is None and state is None else []
    if foreign and not args.overwrite:  # not this train.py's run: files a run would replace are the user's
        parser.error(f"{out} is not a train.py run directory but holds {', '.join(foreign)}, which a run would "
                     "replace; pass --overwrite to replace them or choose another --out")  # fmt: skip
    command = shlex.join(["python", "train.py", *argv])
    if args.resume:
        if record is None:
            parser.error(f"--resume: {out} holds no run record (config.json) to resume")
        args = restore_args(parser, args, explicit, record)
        command = record.get("command", command)
        recorded_threads = record.get("torch_threads")
        if recorded_threads is not None and recorded_threads != args.threads:
            print(f"note: --threads {args.threads} differs from the run's {recorded_threads}: torch's arithmetic "
                  "depends on its thread count, so the resumed run will not equal an uninterrupted one bit for bit",
                  flush=True)  # fmt: skip
    elif state is not None:
        parser.error(f"{out} already holds a run (checkpoint at step {state['timesteps']:,d}); "
                     "pass --resume to continue it or --overwrite to replace it")  # fmt: skip
    else:
        args = _fresh_args(args)
    check_args(parser, args)
    if state is None:
        if record is not None:
            print(f"{out} has no checkpoint yet: starting the run from the beginning", flush=True)
        remove_run(out)
    with control.deferred():  # see StopControl: a signal here waits for the imports to end
        import numba  # noqa: F401
        import stable_baselines3  # noqa: F401
        import torch
        import torch._dynamo  # noqa: F401  (torch's optimizers import it when SB3 builds the model: 1-2 s)

        import agents.vec_env  # noqa: F401  (the compiled kernels' modules)

    torch.set_num_threads(args.threads)
    config = config_from_record(parser, record, record_path) if args.resume else algo_config(args)
    trainer = Trainer(args, config, out, control)
    if state is not None and state["timesteps"] >= trainer.schedule.total and (out / "result.json").exists():
        print(f"{out} is complete ({state['timesteps']:,d} steps); nothing to do", flush=True)
        return 0
    with CompileWatch() as compiling:  # a first run compiles the kernels: say so, instead of a silent minute
        try:
            with control.held():  # see StopControl.held: a first signal stops at the next checkpoint
                trainer.build(state)
                if state is None:
                    record = run_record(args, config, trainer, command)
                    with output_file(record_path):
                        write_json(record_path, record)
                    trainer.start_fresh()
            trainer.train(progress_bar=not args.no_progress)
            with control.held():  # a signal while the last files are written: the run ends complete
                result = trainer.finish(record)
        except TrainingInterrupted:
            if getattr(control, "print_interrupt", True):  # a tuner's control prints its own line
                print(interrupted_message(out), flush=True)
            return 130
        except (ModelLoadError, NormalizationError) as exc:
            parser.error(f"{out}: the checkpoint cannot be loaded: {exc}; rerun with --overwrite")
        finally:
            if trainer.progress is not None:
                trainer.progress.close()
    if compiling.seconds >= 1:
        print(f"numba compiled its kernels in {compiling.seconds:.0f} s (once: later runs load them)", flush=True)
    print(f"wrote {out}/model.zip after {result['timesteps']:,d} steps in {result['wall_time_s']} s", flush=True)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    raise SystemExit(main())
