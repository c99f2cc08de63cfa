"""`agents.model_io.load_model` gives back what stable-baselines3 saved: the same parameters, the
same predictions, the same optimizer state, and a resumed run that trains exactly as one resumed
by `PPO.load` / `SAC.load` (used here only on files these tests write themselves)."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.model_io import ModelLoadError, load_model
from agents.ppo import PPOConfig, make_ppo
from agents.sac import SACConfig, make_sac

OBS = gym.spaces.Box(-np.inf, np.inf, (6,), np.float32)
ACT = gym.spaces.Box(-1, 1, (2,), np.float32)
PPO_CONFIG = PPOConfig(n_envs=2, n_steps=16, batch_size=16, n_epochs=2, net_arch=[8], learning_rate=1e-3)
SAC_CONFIG = SACConfig(n_envs=2, buffer_size=256, batch_size=16, learning_starts=8, net_arch=[8])


class Noisy(gym.Env):
    """Random observations, reward -|action - obs[:2]|: enough for the updates to move the weights."""

    observation_space, action_space = OBS, ACT

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.obs = self.np_random.normal(size=6).astype(np.float32)
        self.t = 0
        return self.obs, {}

    def step(self, action):
        reward = -float(np.abs(action - self.obs[:2]).sum())
        self.obs = self.np_random.normal(size=6).astype(np.float32)
        self.t += 1
        return self.obs, reward, False, self.t >= 20, {}


def _venv():
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    return VecNormalize(DummyVecEnv([Noisy, Noisy]))


def _trained(algo, tmp_path):
    """A model trained a little with this project's constructor, saved by stable-baselines3."""
    make, config = (make_ppo, PPO_CONFIG) if algo == "ppo" else (make_sac, SAC_CONFIG)
    model = make(_venv(), config, seed=3)
    model.learn(64)
    path = tmp_path / f"{algo}.zip"
    model.save(path)
    return model, path


def _optimizers(model):
    if hasattr(model, "actor"):
        return [model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer]
    return [model.policy.optimizer]


def _assert_same_state(a, b):
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], dict):
            _assert_same_state(a[key], b[key])
        elif isinstance(a[key], torch.Tensor):
            assert torch.equal(a[key], b[key]), key
        else:
            assert a[key] == b[key], key


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_loaded_model_has_the_saved_parameters_predictions_and_optimizer_state(algo, tmp_path):
    original, path = _trained(algo, tmp_path)
    loaded = load_model(path, algo, observation_space=OBS, action_space=ACT)
    _assert_same_state(original.policy.state_dict(), loaded.policy.state_dict())
    for saved, restored in zip(_optimizers(original), _optimizers(loaded), strict=True):
        _assert_same_state(saved.state_dict(), restored.state_dict())
    if algo == "sac":
        assert torch.equal(original.log_ent_coef, loaded.log_ent_coef)
    assert (loaded.num_timesteps, loaded._n_updates) == (original.num_timesteps, original._n_updates)
    obs = np.random.default_rng(0).normal(size=(32, 6)).astype(np.float32)
    np.testing.assert_array_equal(
        original.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )
    with pytest.raises(AssertionError):  # loaded without an environment: prediction only
        loaded.learn(16)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_resumed_training_continues_exactly_as_after_sb3_load(algo, tmp_path):
    from stable_baselines3 import PPO, SAC

    original, path = _trained(algo, tmp_path)
    config = PPO_CONFIG if algo == "ppo" else SAC_CONFIG
    ours = load_model(path, algo, env=_venv(), config=config)
    theirs = (PPO if algo == "ppo" else SAC).load(path, env=_venv(), device="cpu")  # a file written above
    assert ours.num_timesteps == original.num_timesteps == 64
    before = {k: v.clone() for k, v in ours.policy.state_dict().items()}
    for model in (ours, theirs):
        model.set_random_seed(11)
        model.learn(64, reset_num_timesteps=False)
    assert ours.num_timesteps == theirs.num_timesteps == 128
    assert ours._n_updates == theirs._n_updates > original._n_updates
    _assert_same_state(ours.policy.state_dict(), theirs.policy.state_dict())
    assert any(not torch.equal(before[k], v) for k, v in ours.policy.state_dict().items())


def test_resumed_model_has_the_recorded_hyperparameters(tmp_path):
    _, path = _trained("ppo", tmp_path)
    config = dataclasses.replace(PPO_CONFIG, clip_range=0.1, ent_coef=0.01, target_kl=0.5, learning_rate=2e-4)
    model = load_model(path, "ppo", env=_venv(), config=config)
    assert (model.n_steps, model.batch_size, model.n_epochs) == (16, 16, 2)
    assert (model.clip_range(1.0), model.lr_schedule(1.0), model.ent_coef, model.target_kl) == (0.1, 2e-4, 0.01, 0.5)
    assert model.policy.optimizer.param_groups[0]["eps"] == 1e-5  # SB3's PPO default, not the file's
    # the keyword overrides of the previous API still apply on top of the config
    model = load_model(path, "ppo", env=_venv(), learning_rate=5e-4, clip_range=0.3, train_freq=4)
    assert (model.lr_schedule(1.0), model.clip_range(1.0)) == (5e-4, 0.3)
    sac_path = _trained("sac", tmp_path)[1]
    assert load_model(sac_path, "sac", env=_venv(), train_freq=4).train_freq.frequency == 4


def test_config_must_fit_the_file_and_the_algorithm(tmp_path):
    _, path = _trained("ppo", tmp_path)
    with pytest.raises(ModelLoadError, match="net_arch"):
        load_model(path, "ppo", env=_venv(), config=dataclasses.replace(PPO_CONFIG, net_arch=[16]))
    with pytest.raises(ModelLoadError, match="PPOConfig"):
        load_model(path, "ppo", env=_venv(), config=SAC_CONFIG)
    with pytest.raises(ModelLoadError, match="learning_rate"):
        load_model(path, "ppo", env=_venv(), config=dataclasses.replace(PPO_CONFIG, learning_rate=float("nan")))
    with pytest.raises(ModelLoadError, match="does not fit|policy.pth"):
        load_model(path, "sac", env=_venv(), config=SAC_CONFIG)
    with pytest.raises(ModelLoadError, match="device"):
        load_model(path, "ppo", env=_venv(), device="cuda")
