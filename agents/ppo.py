"""PPO set up for residual learning (the evaluation loop is `agents.evaluation.evaluate_episodes`).

The defaults of `PPOConfig` come from the tuning runs recorded in docs/training.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

__all__ = ["PPOConfig", "make_ppo"]


@dataclass
class PPOConfig:
    """Hyperparameters of stable-baselines3 PPO for a residual policy learnt from zero (the
    default), `warm_started()` to fine-tune a behaviour-cloned one, `from_scratch()` without a
    baseline. Why these values: docs/training.md ("Learning from zero").
    """

    n_envs: int = 16
    n_steps: int = 512
    batch_size: int = 4096
    n_epochs: int = 10
    learning_rate: float = 1e-4
    gamma: float = 0.98
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = 0.02
    log_std_init: float = -1.5
    net_arch: list[int] = field(default_factory=lambda: [64, 64])
    norm_reward: bool = True

    @classmethod
    def warm_started(cls) -> PPOConfig:
        """Fine-tuning a residual warm-started from the PD prior (`agents.warmstart`): a small
        learning rate and target KL and little exploration noise (exp(-2.5) = 0.08 action units),
        so PPO stays near the cloned policy."""
        return cls(batch_size=2048, learning_rate=3e-5, gamma=0.99, log_std_init=-2.5)

    @classmethod
    def from_scratch(cls) -> PPOConfig:
        """A policy that commands the UAV directly, with nothing to stay close to: 96 environments
        (32 of each part of the all-tasks mixture), short rollouts, exploration of 0.61 action
        units (docs/training.md, "PPO from scratch")."""
        return cls(n_envs=96, n_steps=128, batch_size=2048, learning_rate=3e-4, gamma=0.99, target_kl=None,
                   log_std_init=-0.5)  # fmt: skip

    def to_dict(self) -> dict:
        return asdict(self)


def make_ppo(venv, config: PPOConfig, seed: int, tensorboard_log: str | None = None):
    """A PPO model on `venv` (already wrapped in VecNormalize) with `config`."""
    from stable_baselines3 import PPO

    return PPO(
        "MlpPolicy",
        venv,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip_range,
        ent_coef=config.ent_coef,
        vf_coef=config.vf_coef,
        max_grad_norm=config.max_grad_norm,
        target_kl=config.target_kl,
        policy_kwargs={
            "net_arch": {"pi": list(config.net_arch), "vf": list(config.net_arch)},
            "log_std_init": config.log_std_init,
            "ortho_init": True,
        },
        seed=seed,
        device="cpu",
        tensorboard_log=tensorboard_log,
        verbose=0,
    )
