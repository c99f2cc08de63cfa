"""SAC (stable-baselines3) for residual learning: the off-policy alternative to `agents.ppo`.

`train.py --algo sac` starts it at a zero residual (no warm start); how it compared with PPO is
recorded in docs/training.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

__all__ = ["SACConfig", "make_sac"]


@dataclass
class SACConfig:
    """Hyperparameters of stable-baselines3 SAC for a residual policy.

    The actor's last layer starts near zero (small initial residual); `norm_reward` is off (SAC's
    entropy temperature is tuned against the raw reward scale).
    """

    n_envs: int = 8
    buffer_size: int = 500_000
    batch_size: int = 256
    learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    train_freq: int = 1
    gradient_steps: int = 1
    learning_starts: int = 5_000
    net_arch: list[int] = field(default_factory=lambda: [64, 64])
    norm_reward: bool = False

    @classmethod
    def from_scratch(cls) -> SACConfig:
        """A policy that commands the UAV directly: 24 environments (8 of each part of the
        all-tasks mixture), four gradient steps per vector step, [256, 256] networks, a 1M-sample
        replay buffer (docs/training.md, "From scratch: PPO and SAC")."""
        return cls(n_envs=24, buffer_size=1_000_000, gradient_steps=4, learning_starts=10_000, net_arch=[256, 256])

    def to_dict(self) -> dict:
        return asdict(self)


def make_sac(venv, config: SACConfig, seed: int, tensorboard_log: str | None = None):
    """A SAC model on `venv` (already wrapped in VecNormalize) with `config`."""
    import torch
    from stable_baselines3 import SAC

    model = SAC(
        "MlpPolicy",
        venv,
        buffer_size=config.buffer_size,
        batch_size=config.batch_size,
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        tau=config.tau,
        train_freq=config.train_freq,
        gradient_steps=config.gradient_steps,
        learning_starts=config.learning_starts,
        policy_kwargs={"net_arch": list(config.net_arch)},
        seed=seed,
        device="cpu",
        tensorboard_log=tensorboard_log,
        verbose=0,
    )
    with torch.no_grad():  # start as the baseline: the mean residual ~0
        model.actor.mu.weight.mul_(0.01)
        model.actor.mu.bias.zero_()
    return model
