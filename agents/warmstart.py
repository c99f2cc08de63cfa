"""Warm start of a residual policy: behaviour cloning of a hand-written prior, then critic warm-up.

The warm start hands the policy a known-good direction instead of leaving it to exploration
(why: docs/training.md):

1. `PDResidualPrior`: a residual torque proportional to the horizontal position and velocity
   error (a stiffer outer loop on top of the baseline's). It reads only the environment's
   observation (entries 0-5, see `uav_payload_env.observation`).
2. `behaviour_clone`: roll the prior out on the training environments (through their
   VecNormalize, whose observation statistics it updates as training would) and fit the policy's
   mean action to the prior's by least squares. The policy then starts as "baseline + prior".
3. `frozen_actor` / `warm_up_critic`: train with the actor frozen, so that the value function is fitted to the
   cloned policy before the first policy-gradient step uses it (a random critic's advantages
   would move the policy at random).

Only PPO policies (a Gaussian with a state-independent std, mean = action_net(latent)) are
supported; the clone is of the mean, the std stays at `log_std_init`.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["PDResidualPrior", "actor_parameters", "behaviour_clone", "frozen_actor", "warm_up_critic"]


@dataclass(frozen=True)
class PDResidualPrior:
    """a_roll = kp e_y + kd e_y_dot, a_pitch = -(kp e_x + kd e_x_dot), no thrust or yaw residual.

    In the paper's frames (k down) a positive pitch torque tilts the thrust towards -x, so a
    positive x error (reference ahead of the UAV) asks for a negative pitch residual; roll tilts it
    towards +y. Errors in m and m/s (observation entries 0-1 and 3-4, scale 1); gains in action
    units per metre (per m/s): with residual_scale 0.1, kp = 1.5 is 0.3 N m of torque at 1 m.
    """

    kp: float = 1.5
    kd: float = 1.5

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        action = np.zeros(obs.shape[:-1] + (4,), dtype=np.float32)
        action[..., 1] = self.kp * obs[..., 1] + self.kd * obs[..., 4]
        action[..., 2] = -(self.kp * obs[..., 0] + self.kd * obs[..., 3])
        return np.clip(action, -1.0, 1.0)

    def to_dict(self) -> dict:
        return asdict(self)


def actor_parameters(policy) -> list:
    """The parameters of the policy mean (latent actor layers and the action layer)."""
    return [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]


def _policy_mean(policy, obs_tensor):
    features = policy.extract_features(obs_tensor, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


def behaviour_clone(
    model,
    venv,
    prior,
    rollout_steps: int = 128_000,
    epochs: int = 30,
    batch_size: int = 1024,
    learning_rate: float = 1e-3,
) -> dict:
    """Fit the mean of PPO `model`'s policy to `prior` on states the prior visits.

    Args:
        model: a stable-baselines3 PPO model whose env is `venv`.
        venv: the training VecNormalize (over an `agents.vec_env.SB3VectorEnv`); it is stepped
            `rollout_steps` environment steps with the prior's actions (its observation statistics
            update, as in training) and reset afterwards.
        prior: obs (n, d) -> actions (n, 4) in [-1, 1], on raw (unnormalized) observations.

    Returns:
        {"samples", "mse_first_epoch", "mse_last_epoch"} (mean squared error in action units).
    """
    import torch

    if rollout_steps < venv.num_envs:
        raise ValueError(f"rollout_steps must be >= the number of environments, got {rollout_steps}")
    if epochs < 1:
        raise ValueError(f"epochs must be >= 1, got {epochs}")
    venv.reset()
    observations, actions = [], []
    for _ in range(rollout_steps // venv.num_envs):
        raw = venv.get_original_obs()
        action = prior(raw)
        observations.append(raw.copy())
        actions.append(action)
        venv.step(action)
    venv.reset()
    model._last_obs = None  # PPO's rollout collection resets the env on its first call
    raw_obs = np.concatenate(observations)
    inputs = torch.as_tensor(venv.normalize_obs(raw_obs), dtype=torch.float32)
    targets = torch.as_tensor(np.concatenate(actions), dtype=torch.float32)
    policy = model.policy
    optimizer = torch.optim.Adam(actor_parameters(policy), lr=learning_rate)
    n = len(inputs)
    losses = []
    for _ in range(epochs):
        order = torch.randperm(n)
        total = 0.0
        for start in range(0, n, batch_size):
            idx = order[start : start + batch_size]
            loss = ((_policy_mean(policy, inputs[idx]) - targets[idx]) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(idx)
        losses.append(total / n)
    return {"samples": int(n), "mse_first_epoch": losses[0], "mse_last_epoch": losses[-1]}


@contextmanager
def frozen_actor(policy):
    """Within the block, the actor (mean network and log std) of PPO `policy` gets no gradient."""
    frozen = [*actor_parameters(policy), policy.log_std]
    for p in frozen:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in frozen:
            p.requires_grad_(True)


def warm_up_critic(model, timesteps: int, callback=None, progress_bar: bool = False) -> None:
    """Run `model.learn(timesteps)` with the actor (mean network and log std) frozen."""
    if timesteps <= 0:
        return
    with frozen_actor(model.policy):
        model.learn(timesteps, callback=callback, reset_num_timesteps=False, progress_bar=progress_bar)
