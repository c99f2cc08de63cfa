"""The training run behind train.py: environments, model, model selection, checkpoints, resume.

A run is a sequence of chunks of `chunk_steps` environment steps (the checkpoint period rounded
to whole PPO rollouts). Every chunk starts from a fully specified state: the policy and optimizer
tensors and the normalization statistics of the previous chunk's end, the random generators
seeded from (seed, chunk index), and the training environments reset with seeds drawn from the
same pair. A checkpoint is written at every chunk end, so `--resume` starts where an uninterrupted
run would be and continues exactly as it would have (PPO: bit for bit; SAC: its replay buffer is
not checkpointed, so a resumed SAC run refills it).

The run directory (see `RUN_FILES`):
    config.json      the run record, written once when the run starts: every argument, the
                     hyperparameters, the schedule, seeds, versions. Resume reads it, never rewrites it.
    checkpoints/     ckpt_<steps>.zip, ckpt_<steps>_vecnormalize.npz and state.json (the commit
                     point, written last) for --resume.
    best/            model.zip, vecnormalize.npz and meta.json of the best evaluation, written as one
                     unit (`baselines.rundir.write_unit`): a kill never pairs a model with another
                     step's statistics.
    model.zip, vecnormalize.npz   the final policy and its statistics.
    eval.csv, learning_curve.png, result.json (written when the run ends), tensorboard/.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import platform
import shutil
import time
from pathlib import Path

import numpy as np

from baselines.cli import StopControl
from baselines.rundir import OutputError, output_file, read_json_file
from uav_payload_env.io import atomic_write_bytes, atomic_write_text
from uav_payload_env.scenarios import EVAL_SEED_BASE, TRAIN_SEED_BASE

from .evaluation import evaluate_episodes
from .warmstart import frozen_actor

__all__ = [
    "EVAL_FIELDS",
    "RUN_FILES",
    "Schedule",
    "StopControl",
    "Trainer",
    "TrainingInterrupted",
    "chunk_seed",
    "read_checkpoint_state",
    "remove_run",
]

EVAL_FIELDS = ("timesteps", "wall_time_s", "iae", "iae_mission", "ise", "itae", "rmse", "failed", "return",
               "train_return", "train_episodes")  # fmt: skip
RUN_FILES = ("config.json", "result.json", "model.zip", "vecnormalize.npz", "eval.csv", "learning_curve.png",
             "best", "checkpoints", "tensorboard", "warm_start.json")  # fmt: skip
MAX_ENVS = 4096


class TrainingInterrupted(Exception):
    """SIGINT or SIGTERM arrived; the run stopped at its last checkpoint."""


def chunk_seed(seed: int, chunk: int) -> int:
    """The seed of chunk `chunk` of the run with `seed`: in [TRAIN_SEED_BASE, 2**32 - MAX_ENVS)."""
    drawn = int(np.random.SeedSequence([int(seed), int(chunk)]).generate_state(1, dtype=np.uint32)[0])
    return TRAIN_SEED_BASE + drawn % (2**31 - MAX_ENVS)


class Schedule:
    """When to evaluate and checkpoint, in whole rollouts.

    Args:
        rollout: environment steps per rollout (PPO: n_steps * n_envs; SAC: n_envs).
        total, checkpoint_freq, eval_freq, critic_warmup: as on the command line, in steps.
    """

    def __init__(self, rollout: int, total: int, checkpoint_freq: int, eval_freq: int, critic_warmup: int) -> None:
        self.rollout = int(rollout)
        self.chunk_steps = max(1, round(checkpoint_freq / rollout)) * self.rollout
        self.eval_every = max(1, round(eval_freq / self.chunk_steps))
        self.total = int(math.ceil(total / self.rollout) * self.rollout)
        self.critic_warmup = int(critic_warmup)

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.total / self.chunk_steps)

    def chunk_bounds(self, k: int) -> tuple[int, int]:
        return k * self.chunk_steps, min((k + 1) * self.chunk_steps, self.total)

    def to_dict(self) -> dict:
        return {
            "rollout_steps": self.rollout,
            "chunk_steps": self.chunk_steps,
            "evaluate_every_chunks": self.eval_every,
            "total_timesteps": self.total,
            "critic_warmup_steps": self.critic_warmup,
        }


def read_checkpoint_state(run_dir: Path) -> dict | None:
    """The checkpoint record of `run_dir`, None if there is none; ValueError if it is unusable."""
    path = Path(run_dir) / "checkpoints" / "state.json"
    if not path.exists():
        return None
    try:
        state = read_json_file(path, 16 * 2**20, "checkpoint record")
    except ValueError as exc:
        reason = str(exc).removeprefix(f"{path} ")
        raise ValueError(f"{path} is corrupt ({reason}); rerun with --overwrite") from None
    checks = {
        "timesteps": _is_count, "chunk": _is_count, "model": _is_name, "vecnormalize": _is_name,
        "rows": lambda v: isinstance(v, list) and all(isinstance(r, dict) and _is_count(r.get("timesteps")) and
                                                      _is_number(r.get("iae")) for r in v),
        "best_iae": _is_number, "wall_time_s": _is_number,
        "baseline_iae": lambda v: v is None or _is_number(v),
        "train_returns": lambda v: isinstance(v, list) and all(_is_number(x) for x in v),
    }  # fmt: skip
    parts = state.get("baseline_parts", {}) if isinstance(state, dict) else {}
    if not (isinstance(parts, dict) and all(isinstance(k, str) and _is_number(v) and v > 0 for k, v in parts.items())):
        raise ValueError(f"{path} is corrupt: baseline_parts = {parts!r}; rerun with --overwrite")
    if not isinstance(state, dict):
        raise ValueError(f"{path} is corrupt (not a JSON object); rerun with --overwrite")
    for key, valid in checks.items():
        if key not in state or not valid(state[key]):
            raise ValueError(f"{path} is corrupt: {key} = {state.get(key, 'missing')!r}; rerun with --overwrite")
    for key in ("model", "vecnormalize"):
        name = state[key]
        if not (path.parent / name).is_file():
            raise ValueError(f"{path} names a missing checkpoint file {name!r}; rerun with --overwrite")
    return state


def _is_count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_name(value) -> bool:
    return isinstance(value, str) and "/" not in value and value not in ("", ".", "..")


def remove_run(run_dir: Path) -> None:
    """Delete the files of a train.py run (and nothing else) from `run_dir`."""
    for name in RUN_FILES:
        path = Path(run_dir) / name
        if path.is_symlink():  # the link is the run's entry, not what it points to (kept)
            path.unlink()
        elif path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def write_json(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, default=str) + "\n")


def model_bytes(model) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


def versions() -> dict:
    import gymnasium
    import numba
    import stable_baselines3
    import torch

    import uav_payload_env

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "torch": torch.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gymnasium.__version__,
        "uav_payload_env": uav_payload_env.__version__,
    }


def write_eval_csv(path: Path, rows: list[dict]) -> None:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=EVAL_FIELDS, extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row.get(k, "") for k in EVAL_FIELDS})
    atomic_write_text(path, out.getvalue())


def plot_learning_curve(path: Path, rows: list[dict], baseline_iae, title: str, prior_iae=None) -> None:
    """Mean IAE of the deterministic policy on the evaluation seeds, and the training return."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    steps = [r["timesteps"] for r in rows]
    ax.plot(steps, [r["iae"] for r in rows], "o-", label="deterministic policy, held-out seeds")
    if baseline_iae is not None:
        ax.axhline(baseline_iae, color="k", ls="--", label="baseline alone (zero residual)")
    if prior_iae is not None:
        ax.axhline(prior_iae, color="C2", ls=":", label="baseline + PD prior (the warm start's target)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("mean IAE [m s]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax2.plot(steps, [r["return"] for r in rows], "o-", label="deterministic, held-out seeds")
    train = [(r["timesteps"], r.get("train_return")) for r in rows if r.get("train_return") not in (None, "")]
    if train:
        ax2.plot(*zip(*train, strict=True), "s--", label="stochastic, training episodes of the chunk")
    ax2.set_xlabel("environment steps")
    ax2.set_ylabel("mean episode return")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


def zero_mean_action(model) -> None:
    """Start a residual at exactly zero: the mean action layer's weights and bias set to 0 (PPO's
    `action_net`, SAC's `actor.mu`, whose tanh squashing maps 0 to 0).

    Its step-0 policy is then the baseline alone, bit for bit (the deterministic residual is 0),
    so the best checkpoint by held-out IAE is never worse than the baseline on those seeds. The
    layer's gradient does not vanish (it is the hidden features), so learning starts at once;
    the hidden layers receive gradient from the first update on.
    """
    import torch

    layer = model.policy.action_net if hasattr(model.policy, "action_net") else model.policy.actor.mu  # PPO / SAC
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()


def env_options_of(args) -> dict:
    """The environment options of a run that are not the environment's defaults (action mode,
    reward and its position scale), as `gymnasium.make` keyword arguments; empty for the records
    of runs that trained with the defaults."""
    options = {}
    if getattr(args, "action_mode", "inputs") != "inputs":
        options["action_mode"] = args.action_mode
    if getattr(args, "reward", "tracking") != "tracking":
        options["reward"] = args.reward
        scale = getattr(args, "reward_scale", None)
        if scale is not None and scale != 0.5:  # `RewardWeights.bounded`'s own
            options["reward_weights"] = {"position_scale": scale}
    return options


def agent_view_of(args) -> dict | None:
    """The agent's view of a run without a base ({"extras": [...], "history": k}), else None."""
    if args.base != "none" or getattr(args, "agent_view", None) is None:
        return None
    extras = [] if args.agent_view == "none" else args.agent_view.split(",")
    return {"extras": extras, "history": int(getattr(args, "action_history", 0) or 0)}


def residual_kwargs_of(args) -> dict:
    """The keyword arguments of `agents.vec_env.SB3VectorEnv` for train.py's arguments."""
    if args.base == "none":
        repeat = getattr(args, "action_repeat", 1)
        return {} if repeat == 1 else {"action_repeat": repeat}
    extras = args.obs_extras
    kwargs = {
        "residual_scale": args.residual_scale,
        "include_d_hat": extras in ("dhat", "both", "dhat-rate"),
        "include_base_action": extras in ("base", "both"),
    }
    # Keys added after the first records were written are written only when not at their defaults,
    # so that a record, and the fingerprint of a result, stays what it was for a run that does not
    # use them (the shipped records have no residual_penalty).
    residual = getattr(args, "residual", "torque")
    if residual != "torque":
        kwargs["residual"] = residual
        kwargs["setpoint_scale" if residual == "setpoint" else "accel_scale"] = (
            args.setpoint_scale if residual == "setpoint" else args.accel_scale
        )
    if getattr(args, "action_repeat", 1) != 1:
        kwargs["action_repeat"] = args.action_repeat
    if extras == "dhat-rate":
        kwargs["include_d_hat_rate"] = True
    for name in ("residual_penalty", "residual_rate_penalty"):
        if getattr(args, name, 0.0):
            kwargs[name] = getattr(args, name)
    return kwargs


def log_episode(logger, info: dict) -> None:
    """One ended training episode into the run's logger (TensorBoard), by name, averaged until the
    next dump: its reward terms (`episode_reward/<term>`, the sums over the episode), its cause of
    termination (`termination/<reason>`, 1 or 0; `none`: it ran to its time limit), success
    (`episode/is_success`) and metrics (`episode/<metric>`)."""
    from uav_payload_env.kernels.env_step import REASON_CODES

    code = info.get("termination_code")
    if isinstance(code, int) and 0 <= code < len(REASON_CODES):
        for index, reason in enumerate(REASON_CODES):
            logger.record_mean(f"termination/{reason.lower()}", float(index == code))
    for term, value in (info.get("episode_reward_terms") or {}).items():
        logger.record_mean(f"episode_reward/{term}", float(value))
    for key in ("is_success", "iae", "iae_mission", "max_swing_deg", "control_effort", "failed"):
        if key in info:
            logger.record_mean(f"episode/{key}", float(info[key]))


class Trainer:
    """One run: environments, model, evaluation history, checkpoints.

    Args:
        args: the resolved arguments (`agents.train.build_parser`).
        config: the algorithm's hyperparameters (`agents.ppo.PPOConfig` or `agents.sac.SACConfig`).
        out: the run directory (locked by the caller).
        control: the stop request a signal handler sets.
    """

    def __init__(self, args, config, out: Path, control: StopControl | None = None) -> None:
        self.args, self.config, self.out = args, config, Path(out)
        self.ckpt_dir = self.out / "checkpoints"
        rollout = config.n_steps * config.n_envs if args.algo == "ppo" else config.n_envs
        warmup = args.critic_warmup if args.warm_start == "pd" else 0
        self.schedule = Schedule(rollout, args.timesteps, args.checkpoint_freq, args.eval_freq, warmup)
        self.eval_seeds = [EVAL_SEED_BASE + i for i in range(args.eval_episodes)]
        self.rows: list[dict] = []
        self.best_iae = math.inf
        self.baseline_iae: float | None = None
        self.baseline_parts: dict[str, float] = {}  # a residual on a mixture: its base's IAE per part
        self.chunk = 0
        self.elapsed_before = 0.0
        self.start = time.time()
        self.control = control or StopControl()
        self.progress = None
        self._train_returns: list[float] = []
        self._committed: tuple[str, ...] = ()  # the files of the checkpoint state.json names

    # -- set-up --------------------------------------------------------------------------------
    def residual_kwargs(self) -> dict:
        return residual_kwargs_of(self.args)

    def make_envs(self, n_envs: int, seed: int | None):
        """The run's environments: its task (a registered id or a mixture, `agents.tasks`) with its
        environment options, and for a policy without a base the agent's view of the observation."""
        from .mixture import AgentViewVecEnv
        from .tasks import make_task_env

        args = self.args
        env_kwargs = {"num_threads": getattr(args, "env_threads", "adaptive"), **env_options_of(args)}
        if args.max_episode_steps is not None:
            env_kwargs["max_episode_steps"] = args.max_episode_steps
        if getattr(args, "termination_penalty", None) is not None:
            env_kwargs["reward_weights"] = {
                **env_kwargs.get("reward_weights", {}),
                "termination": args.termination_penalty,
            }
        base = None if args.base == "none" else args.base
        venv = make_task_env(args.env, n_envs, base=base, seed=seed, env_kwargs=env_kwargs, **self.residual_kwargs())
        view = agent_view_of(args)
        return venv if view is None else AgentViewVecEnv(venv, view["extras"], view["history"])

    def build(self, state: dict | None) -> None:
        """Environments and model: fresh, or restored from the checkpoint `state`."""
        from stable_baselines3.common.vec_env import VecNormalize

        from .model_io import load_model
        from .normalization import apply_stats, load_stats
        from .ppo import make_ppo
        from .sac import make_sac

        args, config = self.args, self.config
        self.venv = VecNormalize(
            self.make_envs(config.n_envs, chunk_seed(args.seed, 0)),
            norm_obs=True,
            norm_reward=config.norm_reward,
            clip_obs=10.0,
            gamma=config.gamma,
        )
        self.eval_env = self.make_envs(len(self.eval_seeds), None)
        try:
            import tensorboard  # noqa: F401

            tb = str(self.out / "tensorboard")
        except ImportError:
            tb = None
        if state is None:
            make = make_ppo if args.algo == "ppo" else make_sac
            self.model = make(self.venv, config, seed=args.seed, tensorboard_log=tb)
        else:
            self.model = load_model(self.ckpt_dir / state["model"], args.algo, env=self.venv, config=config)
        # One logger for the whole run: SB3 would otherwise make a new one (and a folder under /tmp)
        # at every learn() call, that is, at every chunk.
        from stable_baselines3.common.logger import Logger, configure

        self.model.set_logger(configure(tb, ["tensorboard"]) if tb else Logger(folder=None, output_formats=[]))
        if state is None:
            return
        apply_stats(self.venv, load_stats(self.ckpt_dir / state["vecnormalize"], self.venv.observation_space.shape[0]))
        self.rows = list(state["rows"])
        self.best_iae = float(state["best_iae"])
        self.baseline_iae = state.get("baseline_iae")
        self.baseline_parts = dict(state.get("baseline_parts") or {})
        self.elapsed_before = float(state["wall_time_s"])
        self.chunk = int(state["chunk"])
        self._train_returns = list(state["train_returns"])
        self._committed = (state["model"], state["vecnormalize"])

    def wall_time(self) -> float:
        return self.elapsed_before + time.time() - self.start

    # -- evaluation and files ------------------------------------------------------------------
    def evaluate(self, policy="model") -> dict:
        """Mean metrics of the deterministic `policy` ("model", None for zero residual, or a function)."""
        if policy == "model":

            def policy(obs):
                action, _ = self.model.predict(self.venv.normalize_obs(obs), deterministic=True)
                return action

        episodes = evaluate_episodes(self.eval_env, policy, self.eval_seeds)
        keys = ("iae", "iae_mission", "ise", "itae", "rmse", "failed", "return")
        metrics = {k: float(np.mean([e[k] for e in episodes])) for k in keys if k in episodes[0]}
        for name, (start, stop) in self.eval_parts().items():  # a mixture: each part's mission IAE
            metrics[f"iae_mission:{name}"] = float(np.mean([e["iae_mission"] for e in episodes[start:stop]]))
        return metrics

    def eval_parts(self) -> dict[str, tuple[int, int]]:
        """The rows (start, stop) of each part of a mixture's evaluation episodes (none for one task)."""
        names = getattr(self.eval_env, "names", None)
        if names is None:
            return {}
        offsets = self.eval_env.offsets
        return {name: (int(offsets[j]), int(offsets[j + 1])) for j, name in enumerate(names)}

    @property
    def _score_name(self) -> str:
        return "worst part ratio" if self.baseline_parts else "mission IAE"

    def selection_score(self, metrics: dict) -> float:
        """What `best/` minimizes: the mission IAE (a crashed episode's remaining time charged at the
        error bound), or, for a residual on a mixture, the worst ratio of a part's mission IAE to its
        base's on the same episodes, so that the kept policy is better than its base on every part of
        the held-out episodes, not on their mean alone (a few hard episodes of one part dominate it)."""
        if self.baseline_parts:
            return max(metrics[f"iae_mission:{name}"] / base for name, base in self.baseline_parts.items())
        return metrics.get("iae_mission", metrics["iae"])

    def record_evaluation(self) -> None:
        from .normalization import save_stats

        metrics = self.evaluate()
        row = {"timesteps": int(self.model.num_timesteps), "wall_time_s": round(self.wall_time(), 1), **metrics}
        if self._train_returns:
            row["train_return"] = float(np.mean(self._train_returns))
            row["train_episodes"] = len(self._train_returns)
        self._train_returns = []
        self.rows.append(row)
        with output_file(self.out / "eval.csv"):
            write_eval_csv(self.out / "eval.csv", self.rows)
        # Selection by `selection_score`, never with more failures than at step 0.
        score = self.selection_score(metrics)
        if score < self.best_iae and metrics["failed"] <= self.rows[0]["failed"] + 1e-9:
            self.best_iae = score
            from baselines.rundir import write_unit

            def write(folder: Path) -> None:
                atomic_write_bytes(folder / "model.zip", model_bytes(self.model))
                save_stats(folder / "vecnormalize.npz", self.venv)
                write_json(folder / "meta.json", {**row, "selection_score": score})

            with output_file(self.out / "best"):
                write_unit(self.out / "best", write)
        self.log(
            f"[eval] steps {row['timesteps']:>9,d}  IAE {metrics['iae']:.3f}  ISE {metrics['ise']:.3f}  "
            f"ITAE {metrics['itae']:.2f}  failed {metrics['failed']:.2f}  (best {self._score_name} {self.best_iae:.3f})"
        )
        if self.control.on_evaluation is not None:
            self.control.on_evaluation(row, self.baseline_iae)

    def checkpoint(self) -> None:
        """Checkpoint at a chunk boundary; state.json, written last, is the commit point. A write
        that fails (OutputError) leaves the last checkpoint as it was and removes this one's files."""
        from .normalization import save_stats

        steps = int(self.model.num_timesteps)
        model_name, stats_name = f"ckpt_{steps}.zip", f"ckpt_{steps}_vecnormalize.npz"
        state = {
            "timesteps": steps,
            "chunk": self.chunk,
            "model": model_name,
            "vecnormalize": stats_name,
            "rows": self.rows,
            "best_iae": self.best_iae,
            "baseline_iae": self.baseline_iae,
            "baseline_parts": self.baseline_parts,
            "wall_time_s": self.wall_time(),
            "train_returns": self._train_returns,
        }
        try:
            with output_file(self.ckpt_dir):
                self.ckpt_dir.mkdir(exist_ok=True)
                atomic_write_bytes(self.ckpt_dir / model_name, model_bytes(self.model))
                save_stats(self.ckpt_dir / stats_name, self.venv)
                write_json(self.ckpt_dir / "state.json", state)
        except OutputError:  # state.json was not replaced: its checkpoint stands, this one's files go
            for name in {model_name, stats_name} - set(self._committed):
                with contextlib.suppress(OSError):
                    (self.ckpt_dir / name).unlink(missing_ok=True)
            raise
        self._committed = (model_name, stats_name)
        for old in self.ckpt_dir.glob("ckpt_*"):
            if old.name not in (model_name, stats_name):
                old.unlink(missing_ok=True)

    def log(self, line: str) -> None:
        if self.progress is not None:
            self.progress.write(line)
        else:
            print(line, flush=True)

    # -- the run -------------------------------------------------------------------------------
    def warm_start(self) -> dict:
        """Behaviour-clone the PD prior into the fresh model (agents.warmstart); returns the record."""
        from .warmstart import PDResidualPrior, behaviour_clone

        prior = PDResidualPrior(self.args.prior_kp, self.args.prior_kd)
        prior_metrics = self.evaluate(prior)
        start = time.time()
        result = behaviour_clone(self.model, self.venv, prior, rollout_steps=self.args.bc_steps)
        result.update(prior=prior.to_dict(), prior_alone=prior_metrics, wall_time_s=round(time.time() - start, 1))
        self.log(
            f"[warm start] PD prior alone: mean IAE {prior_metrics['iae']:.3f}; cloned from {result['samples']:,d} "
            f"samples (MSE {result['mse_last_epoch']:.2e}) in {result['wall_time_s']} s"
        )
        return result

    def start_fresh(self) -> dict:
        """Baseline evaluation, warm start, the step-0 evaluation and checkpoint; returns extra record."""
        extra = {}
        if self.args.base != "none":
            base = self.evaluate(None)
            self.baseline_iae = base["iae"]
            self.baseline_parts = {name: base[f"iae_mission:{name}"] for name in self.eval_parts()}
            self.log(f"[eval] baseline {self.args.base} alone: mean IAE {self.baseline_iae:.3f}")
        if self.args.warm_start == "pd":
            extra["warm_start"] = self.warm_start()
            with output_file(self.out / "warm_start.json"):
                write_json(self.out / "warm_start.json", extra["warm_start"])
        elif self.args.base != "none":
            zero_mean_action(self.model)
        self.record_evaluation()
        self.checkpoint()
        return extra

    def _callback(self):
        from stable_baselines3.common.callbacks import BaseCallback

        trainer = self

        class Step(BaseCallback):
            def _on_step(self) -> bool:
                for info in self.locals.get("infos", ()):
                    episode = info.get("episode") if isinstance(info, dict) else None
                    if episode is not None:
                        trainer._train_returns.append(float(episode["r"]))
                        log_episode(self.logger, info)
                if trainer.progress is not None and self.n_calls % 64 == 0:
                    trainer.progress.n = int(self.model.num_timesteps)
                    trainer.progress.refresh()
                return not trainer.control.stop_requested

        return Step()

    def train(self, progress_bar: bool = True) -> None:
        """Run the remaining chunks; raises TrainingInterrupted on a stop request."""
        if progress_bar:
            from tqdm import tqdm

            self.progress = tqdm(total=self.schedule.total, initial=int(self.model.num_timesteps), unit="step",
                                 dynamic_ncols=True, desc="train")  # fmt: skip
        try:
            while self.chunk < self.schedule.n_chunks:
                lo, hi = self.schedule.chunk_bounds(self.chunk)
                self.model.set_random_seed(chunk_seed(self.args.seed, self.chunk))
                self.model._last_obs = None  # SB3 resets the environments at the start of learn()
                frozen = self.args.algo == "ppo" and lo < self.schedule.critic_warmup
                self.control.in_learn = True
                try:
                    with frozen_actor(self.model.policy) if frozen else contextlib.nullcontext():
                        self.model.learn(hi - lo, callback=self._callback(), reset_num_timesteps=False)
                finally:
                    self.control.in_learn = False
                if self.control.stop_requested:
                    raise TrainingInterrupted
                self.chunk += 1
                last = self.chunk == self.schedule.n_chunks
                with self.control.held():  # a signal here stops the run after the checkpoint
                    if last or self.chunk % self.schedule.eval_every == 0:
                        self.record_evaluation()
                    self.checkpoint()
                if self.control.stop_requested:
                    raise TrainingInterrupted
        finally:
            if self.progress is not None:
                self.progress.close()
                self.progress = None

    def finish(self, record: dict) -> dict:
        """Final model, statistics, learning curve and result.json (written last: a run without it
        is finished by --resume from its last checkpoint)."""
        from .normalization import save_stats

        with output_file(self.out / "model.zip"):
            atomic_write_bytes(self.out / "model.zip", model_bytes(self.model))
            save_stats(self.out / "vecnormalize.npz", self.venv)
        args = self.args
        warm = json.loads((self.out / "warm_start.json").read_text()) if (self.out / "warm_start.json").exists() else {}
        title = f"{args.base} residual on {args.env}, seed {args.seed}" if args.base != "none" else f"PPO on {args.env}"
        with output_file(self.out / "learning_curve.png"):
            plot_learning_curve(self.out / "learning_curve.png", self.rows, self.baseline_iae, title,
                                prior_iae=warm.get("prior_alone", {}).get("iae"))  # fmt: skip
        result = {
            "command": record["command"],
            "wall_time_s": round(self.wall_time(), 1),
            "timesteps": int(self.model.num_timesteps),
            "final": self.rows[-1],
            "best_iae": self.best_iae,
            "baseline_iae": self.baseline_iae,
            "warm_start": warm or None,
        }
        with output_file(self.out / "result.json"):
            write_json(self.out / "result.json", result)
        return result
