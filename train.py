"""Train a residual policy (PPO or SAC) on top of a baseline controller, or a policy from scratch.

    python train.py --base dobc --seed 0 --out runs/dobc_s0

With a baseline and PPO (the default), the policy is warm-started (`agents.warmstart`): its mean
is behaviour-cloned from a PD residual prior (--prior-kp, --prior-kd) and its value function is
fitted with the actor frozen (--critic-warmup steps) before PPO fine-tunes both.

Writes into --out: model.zip (final policy), vecnormalize.npz (its observation statistics),
best_model.zip and best_vecnormalize.npz (best mean IAE on the held-out evaluation seeds),
config.json (every argument, versions, seeds), eval.csv (one row per evaluation),
learning_curve.png, checkpoints/ (for --resume) and tensorboard/ when TensorBoard is installed.
An existing run is never overwritten without --overwrite; --resume continues it from its last
checkpoint. See docs/training.md.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT_TIMESTEPS = {"sac": 300_000, "ppo": 1_000_000}
EVAL_SEED_BASE = 1_000_000  # evaluation seeds; training seeds are < EVAL_SEED_BASE (disjoint)
MAX_TRAIN_SEED = 100_000
ARTEFACTS = ("model.zip", "vecnormalize.npz", "config.json", "eval.csv")
EVAL_FIELDS = ("timesteps", "wall_time_s", "iae", "ise", "itae", "rmse", "failed", "return")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python train.py",
        description="Train a residual policy (PPO or SAC) over a baseline (dobc, reference), or from scratch (none).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--base",
        choices=("dobc", "reference", "none"),
        default="dobc",
        help="baseline under the residual",
    )
    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo", help="RL algorithm (docs/training.md)")
    p.add_argument("--env", default="UAVPayloadRandomized-v0", help="registered environment id to train on")
    p.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help="total environment steps, critic warm-up included (default: 1,000,000 for ppo, 300,000 for sac; "
        "with --resume: the run's own total)",
    )
    p.add_argument("--seed", type=int, default=0, help=f"training seed, 0 <= seed < {MAX_TRAIN_SEED}")
    p.add_argument("--out", type=Path, required=True, help="run directory")
    p.add_argument("--n-envs", type=int, default=None, help="parallel environments (default: PPO config)")
    p.add_argument("--residual-scale", type=float, default=0.1, help="residual authority, fraction per channel")
    p.add_argument(
        "--obs-extras",
        choices=("none", "dhat", "base", "both"),
        default="none",
        help="append the observer's d_hat and/or the base command to the observation",
    )
    p.add_argument(
        "--warm-start",
        choices=("pd", "none"),
        default=None,
        help="pd: behaviour-clone the PD residual prior, then warm up the critic (default: pd for a PPO "
        "residual, none otherwise)",
    )
    p.add_argument("--prior-kp", type=float, default=1.5, help="PD prior: action units per m of position error")
    p.add_argument("--prior-kd", type=float, default=1.5, help="PD prior: action units per m/s of velocity error")
    p.add_argument("--bc-steps", type=int, default=128_000, help="environment steps of prior rollouts to clone")
    p.add_argument("--critic-warmup", type=int, default=100_000, help="steps with the actor frozen after cloning")
    p.add_argument("--learning-rate", type=float, default=None, help="learning rate (default: config)")
    p.add_argument("--log-std-init", type=float, default=None, help="initial log std of the policy")
    p.add_argument("--gamma", type=float, default=None, help="discount factor (default: config)")
    p.add_argument("--n-steps", type=int, default=None, help="rollout length per environment")
    p.add_argument("--batch-size", type=int, default=None, help="PPO minibatch size")
    p.add_argument("--net-arch", type=str, default=None, help="hidden layers, e.g. 64,64")
    p.add_argument("--eval-freq", type=int, default=50_000, help="evaluate every this many steps")
    p.add_argument("--eval-episodes", type=int, default=16, help="held-out evaluation episodes (seeds)")
    p.add_argument("--checkpoint-freq", type=int, default=50_000, help="checkpoint every this many steps")
    p.add_argument("--max-episode-steps", type=int, default=None, help="override the registered time limit")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 keeps runs reproducible)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run in --out")
    p.add_argument("--smoke", action="store_true", help="tiny run for tests: seconds, every artefact")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def check_args(parser: argparse.ArgumentParser, args) -> None:
    import uav_payload_env

    if args.env not in uav_payload_env.ENV_IDS:
        parser.error(f"--env {args.env!r} is not registered; available: {', '.join(sorted(uav_payload_env.ENV_IDS))}")
    positive = ("timesteps", "eval_freq", "eval_episodes", "checkpoint_freq", "threads")
    for name in positive:
        if getattr(args, name) is not None and getattr(args, name) <= 0:
            parser.error(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
    for name in ("n_envs", "n_steps", "batch_size", "max_episode_steps"):
        value = getattr(args, name)
        if value is not None and value <= 0:
            parser.error(f"--{name.replace('_', '-')} must be positive, got {value}")
    if not 0 <= args.seed < MAX_TRAIN_SEED:
        parser.error(f"--seed must be in [0, {MAX_TRAIN_SEED}), got {args.seed}")
    if not (0 < args.residual_scale <= 1) or not math.isfinite(args.residual_scale):
        parser.error(f"--residual-scale must be in (0, 1], got {args.residual_scale}")
    if args.learning_rate is not None and not (0 < args.learning_rate < 1):
        parser.error(f"--learning-rate must be in (0, 1), got {args.learning_rate}")
    if args.gamma is not None and not (0 < args.gamma < 1):
        parser.error(f"--gamma must be in (0, 1), got {args.gamma}")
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
        args.warm_start = "pd" if args.algo == "ppo" and args.base != "none" else "none"
    if args.warm_start == "pd" and (args.algo != "ppo" or args.base == "none"):
        parser.error("--warm-start pd needs --algo ppo and a baseline (--base dobc or reference)")
    for name in ("prior_kp", "prior_kd"):
        value = getattr(args, name)
        if not math.isfinite(value) or value < 0:
            parser.error(f"--{name.replace('_', '-')} must be finite and >= 0, got {value}")
    if args.bc_steps <= 0:
        parser.error(f"--bc-steps must be positive, got {args.bc_steps}")
    if args.critic_warmup < 0:
        parser.error(f"--critic-warmup must be >= 0, got {args.critic_warmup}")


def algo_config(args):
    """The algorithm's hyperparameters: its defaults, with the command line's overrides."""
    from agents.ppo import PPOConfig
    from agents.sac import SACConfig

    config = SACConfig()
    if args.algo == "ppo":
        config = PPOConfig() if args.base != "none" else PPOConfig.from_scratch()
    if args.smoke and args.algo == "ppo":
        config.n_envs, config.n_steps, config.batch_size, config.n_epochs = 2, 64, 64, 2
    if args.smoke and args.algo == "sac":
        config.n_envs, config.batch_size, config.learning_starts, config.buffer_size = 2, 32, 64, 10_000
    if args.n_envs is not None:
        config.n_envs = args.n_envs
    if args.n_steps is not None:
        config.n_steps = args.n_steps
    if args.batch_size is not None:
        config.batch_size = args.batch_size
    if args.learning_rate is not None:
        config.learning_rate = args.learning_rate
    if args.log_std_init is not None:
        config.log_std_init = args.log_std_init
    if args.gamma is not None:
        config.gamma = args.gamma
    if args.net_arch is not None:
        config.net_arch = [int(v) for v in args.net_arch.split(",")]
    return config


def residual_kwargs(args) -> dict:
    if args.base == "none":
        return {}
    return {
        "residual_scale": args.residual_scale,
        "include_d_hat": args.obs_extras in ("dhat", "both"),
        "include_base_action": args.obs_extras in ("base", "both"),
    }


def make_envs(args, config, n_envs: int, seed: int):
    from agents.vec_env import make_sb3_vec_env

    env_kwargs = {} if args.max_episode_steps is None else {"max_episode_steps": args.max_episode_steps}
    base = None if args.base == "none" else args.base
    return make_sb3_vec_env(args.env, n_envs, base=base, seed=seed, env_kwargs=env_kwargs, **residual_kwargs(args))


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


def write_json(path: Path, data: dict) -> None:
    from uav_payload_env.io import atomic_write_text

    atomic_write_text(path, json.dumps(data, indent=2, default=str) + "\n")


def save_model(model, path: Path) -> None:
    """model.save to a temporary name, then an atomic rename."""
    buffer = io.BytesIO()
    model.save(buffer)
    from uav_payload_env.io import atomic_write_bytes

    atomic_write_bytes(path, buffer.getvalue())


def write_eval_csv(path: Path, rows: list[dict]) -> None:
    from uav_payload_env.io import atomic_write_text

    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=EVAL_FIELDS)
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row[k] for k in EVAL_FIELDS})
    atomic_write_text(path, out.getvalue())


def plot_learning_curve(
    path: Path, rows: list[dict], baseline_iae: float | None, title: str, prior_iae: float | None = None
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    steps = [r["timesteps"] for r in rows]
    ax.plot(steps, [r["iae"] for r in rows], "o-", label="policy, mean IAE on held-out seeds")
    if baseline_iae is not None:
        ax.axhline(baseline_iae, color="k", ls="--", label="baseline alone (zero residual)")
    if prior_iae is not None:
        ax.axhline(prior_iae, color="C2", ls=":", label="baseline + PD prior (the warm start's target)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("mean IAE [m s]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    from uav_payload_env.io import atomic_write_bytes

    atomic_write_bytes(path, buffer.getvalue())


class Trainer:
    """Holds the run: environments, model, evaluation history, checkpoints."""

    def __init__(self, args, config, out: Path) -> None:
        self.args, self.config, self.out = args, config, out
        self.ckpt_dir = out / "checkpoints"
        self.rows: list[dict] = []
        self.best_iae = math.inf
        self.baseline_iae: float | None = None
        self.start = time.time()
        self.elapsed_before = 0.0
        self.eval_seeds = [EVAL_SEED_BASE + i for i in range(args.eval_episodes)]

    def build(self, resume_state: dict | None) -> None:
        from stable_baselines3.common.vec_env import VecNormalize

        from agents.model_io import load_model
        from agents.normalization import apply_stats, load_stats
        from agents.ppo import make_ppo
        from agents.sac import make_sac

        args, config = self.args, self.config
        train_env = make_envs(args, config, config.n_envs, args.seed * config.n_envs)
        self.venv = VecNormalize(
            train_env,
            norm_obs=True,
            norm_reward=config.norm_reward,
            clip_obs=10.0,
            gamma=config.gamma,
        )
        self.eval_env = make_envs(args, config, len(self.eval_seeds), EVAL_SEED_BASE)
        try:
            import tensorboard  # noqa: F401

            tb = str(self.out / "tensorboard")
        except ImportError:
            tb = None
        if resume_state is None:
            make = make_ppo if args.algo == "ppo" else make_sac
            self.model = make(self.venv, config, seed=args.seed, tensorboard_log=tb)
            return
        ckpt = self.ckpt_dir / resume_state["model"]
        self.model = load_model(
            ckpt,
            args.algo,
            env=self.venv,
            learning_rate=config.learning_rate,
            clip_range=getattr(config, "clip_range", None),
            train_freq=getattr(config, "train_freq", 1),
        )
        self.model.tensorboard_log = tb
        apply_stats(
            self.venv,
            load_stats(self.ckpt_dir / resume_state["vecnormalize"], self.venv.observation_space.shape[0]),
        )
        self.rows = resume_state["rows"]
        self.best_iae = resume_state["best_iae"]
        self.baseline_iae = resume_state["baseline_iae"]
        self.elapsed_before = resume_state["wall_time_s"]

    def warm_start(self) -> dict:
        """Behaviour-clone the PD prior into the fresh model (agents.warmstart); returns the record."""
        from agents.warmstart import PDResidualPrior, behaviour_clone

        prior = PDResidualPrior(self.args.prior_kp, self.args.prior_kd)
        prior_metrics = self.evaluate(act=prior)
        start = time.time()
        result = behaviour_clone(self.model, self.venv, prior, rollout_steps=self.args.bc_steps)
        result.update(prior=prior.to_dict(), prior_alone=prior_metrics, wall_time_s=round(time.time() - start, 1))
        print(
            f"[warm start] PD prior alone: mean IAE {prior_metrics['iae']:.3f}; cloned from {result['samples']:,d} "
            f"samples (MSE {result['mse_last_epoch']:.2e}) in {result['wall_time_s']} s",
            flush=True,
        )
        return result

    def wall_time(self) -> float:
        return self.elapsed_before + time.time() - self.start

    def evaluate(self, zero_residual: bool = False, act=None) -> dict:
        from agents.ppo import evaluate_episodes

        if act is not None:
            pass
        elif zero_residual:

            def act(obs):
                return np.zeros((obs.shape[0], 4), dtype=np.float32)
        else:

            def act(obs):
                action, _ = self.model.predict(self.venv.normalize_obs(obs), deterministic=True)
                return action

        episodes = evaluate_episodes(self.eval_env, act, self.eval_seeds)
        return {k: float(np.mean([e[k] for e in episodes])) for k in ("iae", "ise", "itae", "rmse", "failed", "return")}

    def record_evaluation(self) -> None:
        from agents.normalization import save_stats

        metrics = self.evaluate()
        row = {
            "timesteps": int(self.model.num_timesteps),
            "wall_time_s": round(self.wall_time(), 1),
            **metrics,
        }
        self.rows.append(row)
        write_eval_csv(self.out / "eval.csv", self.rows)
        if metrics["iae"] < self.best_iae and metrics["failed"] <= self.rows[0]["failed"] + 1e-9:
            self.best_iae = metrics["iae"]
            save_model(self.model, self.out / "best_model.zip")
            save_stats(self.out / "best_vecnormalize.npz", self.venv)
        print(
            f"[eval] steps {row['timesteps']:>9,d}  IAE {metrics['iae']:.3f}  ISE {metrics['ise']:.3f}  "
            f"ITAE {metrics['itae']:.2f}  failed {metrics['failed']:.2f}  (best IAE {self.best_iae:.3f})",
            flush=True,
        )

    def checkpoint(self) -> None:
        from agents.normalization import save_stats

        self.ckpt_dir.mkdir(exist_ok=True)
        steps = int(self.model.num_timesteps)
        model_name, stats_name = f"ckpt_{steps}.zip", f"ckpt_{steps}_vecnormalize.npz"
        save_model(self.model, self.ckpt_dir / model_name)
        save_stats(self.ckpt_dir / stats_name, self.venv)
        state = {
            "timesteps": steps,
            "model": model_name,
            "vecnormalize": stats_name,
            "rows": self.rows,
            "best_iae": self.best_iae,
            "baseline_iae": self.baseline_iae,
            "wall_time_s": self.wall_time(),
        }
        write_json(self.ckpt_dir / "state.json", state)  # the commit point: written last, atomically
        for old in self.ckpt_dir.glob("ckpt_*"):
            if old.name not in (model_name, stats_name):
                old.unlink(missing_ok=True)


def make_callback(trainer: Trainer):
    from stable_baselines3.common.callbacks import BaseCallback

    class Periodic(BaseCallback):
        def __init__(self):
            super().__init__()
            done = trainer.rows[-1]["timesteps"] if trainer.rows else 0
            self.next_eval = done + trainer.args.eval_freq
            self.next_ckpt = (
                trainer.model.num_timesteps // trainer.args.checkpoint_freq + 1
            ) * trainer.args.checkpoint_freq

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_eval:
                trainer.record_evaluation()
                self.next_eval += trainer.args.eval_freq
            if self.num_timesteps >= self.next_ckpt:
                trainer.checkpoint()
                self.next_ckpt += trainer.args.checkpoint_freq
            return True

    return Periodic()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.smoke:
        args.timesteps = min(args.timesteps or 512, 512) if not args.resume else args.timesteps
        args.eval_freq = min(args.eval_freq, 256)
        args.checkpoint_freq = min(args.checkpoint_freq, 256)
        args.eval_episodes = min(args.eval_episodes, 2)
        args.max_episode_steps = args.max_episode_steps or 100
        args.bc_steps = min(args.bc_steps, 256)
        args.critic_warmup = min(args.critic_warmup, 128)
    if args.timesteps is None and not args.resume:
        args.timesteps = DEFAULT_TIMESTEPS[args.algo]
    check_args(parser, args)
    import torch

    from agents.normalization import save_stats

    torch.set_num_threads(args.threads)
    out: Path = args.out
    existing = [name for name in ARTEFACTS if (out / name).exists()] + (
        ["checkpoints/state.json"] if (out / "checkpoints" / "state.json").exists() else []
    )
    resume_state = None
    if args.resume:
        state_path = out / "checkpoints" / "state.json"
        if not state_path.exists():
            parser.error(f"--resume: {state_path} does not exist (no checkpoint to resume from)")
        saved = json.loads((out / "config.json").read_text())
        for key in (
            "algo",
            "base",
            "env",
            "seed",
            "obs_extras",
            "residual_scale",
            "warm_start",
            "prior_kp",
            "prior_kd",
        ):
            if key in saved["args"] and saved["args"][key] != getattr(args, key):
                parser.error(f"--resume: --{key.replace('_', '-')} differs from the run's ({saved['args'][key]!r})")
        resume_state = json.loads(state_path.read_text())
        if args.timesteps is None:
            args.timesteps = saved["args"]["timesteps"]
    elif existing and not args.overwrite:
        parser.error(f"{out} already holds a run ({', '.join(existing)}); pass --resume to continue it or --overwrite")
    out.mkdir(parents=True, exist_ok=True)
    config = algo_config(args)
    trainer = Trainer(args, config, out)
    trainer.build(resume_state)
    record = {
        "command": " ".join(["python train.py", *(argv if argv is not None else sys.argv[1:])]),
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "algo": args.algo,
        "hyperparameters": config.to_dict(),
        "residual": residual_kwargs(args),
        "seeds": {
            "training_envs": [args.seed * config.n_envs + i for i in range(config.n_envs)],
            "torch_and_sb3": args.seed,
            "evaluation": trainer.eval_seeds,
        },
        "versions": versions(),
        "platform": platform.platform(),
    }
    if resume_state is not None and "warm_start" in saved:
        record["warm_start"] = saved["warm_start"]
    write_json(out / "config.json", record)
    if resume_state is None:
        if args.base != "none":
            trainer.baseline_iae = trainer.evaluate(zero_residual=True)["iae"]
            print(
                f"[eval] baseline {args.base} alone: mean IAE {trainer.baseline_iae:.3f}",
                flush=True,
            )
        if args.warm_start == "pd":
            record["warm_start"] = trainer.warm_start()
            write_json(out / "config.json", record)
        trainer.record_evaluation()  # the policy before any RL update, at step 0
    if args.warm_start == "pd":
        from agents.warmstart import warm_up_critic

        frozen = min(args.critic_warmup, args.timesteps) - trainer.model.num_timesteps
        if frozen > 0:
            print(f"[warm start] fitting the value function for {frozen:,d} steps, actor frozen", flush=True)
            warm_up_critic(trainer.model, frozen, callback=make_callback(trainer), progress_bar=not args.no_progress)
    remaining = args.timesteps - trainer.model.num_timesteps
    if remaining > 0:
        trainer.model.learn(
            total_timesteps=remaining,
            callback=make_callback(trainer),
            reset_num_timesteps=resume_state is None and args.warm_start != "pd",
            progress_bar=not args.no_progress,
        )
    if not trainer.rows or trainer.rows[-1]["timesteps"] != trainer.model.num_timesteps:
        trainer.record_evaluation()
    save_model(trainer.model, out / "model.zip")
    save_stats(out / "vecnormalize.npz", trainer.venv)
    trainer.checkpoint()
    plot_learning_curve(
        out / "learning_curve.png",
        trainer.rows,
        trainer.baseline_iae,
        f"{args.base} residual on {args.env}, seed {args.seed}" if args.base != "none" else f"PPO on {args.env}",
        prior_iae=record.get("warm_start", {}).get("prior_alone", {}).get("iae"),
    )
    record["wall_time_s"] = round(trainer.wall_time(), 1)
    record["final"] = trainer.rows[-1]
    record["best_iae"] = trainer.best_iae
    record["baseline_iae"] = trainer.baseline_iae
    write_json(out / "config.json", record)
    print(
        f"wrote {out}/model.zip after {trainer.model.num_timesteps:,d} steps in {record['wall_time_s']} s",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    raise SystemExit(main())
