"""agents.warmstart: the PD prior's signs and gains, behaviour cloning, critic warm-up."""

import numpy as np
import pytest

from agents.warmstart import PDResidualPrior, behaviour_clone, warm_up_critic


def test_prior_reads_the_documented_observation_entries():
    obs = np.zeros((3, 36), np.float32)
    obs[0, 0], obs[1, 1], obs[2, 3] = 0.2, 0.2, 0.1  # e_x, e_y, e_x_dot
    action = PDResidualPrior(kp=1.5, kd=2.0)(obs)
    np.testing.assert_allclose(action[0], [0, 0, -0.3, 0], atol=1e-7)
    np.testing.assert_allclose(action[1], [0, 0.3, 0, 0], atol=1e-7)
    np.testing.assert_allclose(action[2], [0, 0, -0.2, 0], atol=1e-7)
    big = np.zeros((1, 36), np.float32)
    big[0, :6] = 100.0
    assert np.all(np.abs(PDResidualPrior()(big)) <= 1.0)  # clipped to the action box


@pytest.mark.parametrize("axis", [0, 1])
def test_prior_alone_pulls_the_uav_towards_the_reference(axis):
    """Physics check of the signs: hover with a 1 m offset, residual prior on a Reference base.

    With the prior the offset along `axis` shrinks faster than with the baseline alone.
    """
    import gymnasium as gym

    from agents.residual import ResidualWrapper

    def final_error(prior):
        env = ResidualWrapper(gym.make("UAVPayloadHover-v0", wind="none"), base="reference")
        state = np.zeros(16)
        state[axis] = -1.0  # the reference (origin) is 1 m ahead along +axis: e = +1
        obs, _ = env.reset(seed=0, options={"initial_state": state})
        for _ in range(100):  # 1 s
            obs, *_ = env.step(prior(obs[None])[0])
        return abs(float(obs[axis]))

    zero = final_error(lambda o: np.zeros((1, 4), np.float32))
    assert final_error(PDResidualPrior(kp=1.5, kd=0.0)) < zero - 0.01


@pytest.mark.parametrize("kwargs", [{"kp": -1.0}, {"kd": float("nan")}, {"kp": float("inf")}])
def test_prior_rejects_bad_gains(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        PDResidualPrior(**kwargs)


@pytest.fixture(scope="module")
def ppo_on_residual_env():
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.ppo import PPOConfig, make_ppo
    from agents.vec_env import make_sb3_vec_env

    config = PPOConfig(n_envs=4, n_steps=64, batch_size=128, n_epochs=2)
    env = make_sb3_vec_env("UAVPayloadRandomized-v0", 4, base="dobc", seed=3, env_kwargs={"max_episode_steps": 200})
    venv = VecNormalize(env, gamma=config.gamma, clip_obs=10.0)
    return make_ppo(venv, config, seed=0), venv


def test_behaviour_clone_fits_the_prior_on_its_own_states(ppo_on_residual_env):
    model, venv = ppo_on_residual_env
    prior = PDResidualPrior()
    record = behaviour_clone(model, venv, prior, rollout_steps=16_000, epochs=30)
    assert record["samples"] == 16_000 and record["mse_last_epoch"] < 0.05 * record["mse_first_epoch"]
    # Held-out states of the prior's own rollout: the cloned mean is the prior's action.
    venv.training = False
    venv.reset()
    errors, scale = [], []
    for _ in range(100):
        raw = venv.get_original_obs()
        action, _ = model.predict(venv.normalize_obs(raw), deterministic=True)
        target = prior(raw)
        errors.append(action - target)
        scale.append(target)
        venv.step(target)
    venv.training = True
    rms_error, rms_target = np.sqrt(np.mean(np.square(errors))), np.sqrt(np.mean(np.square(scale)))
    # 16k samples from 200-step episodes: measured 11% RMS on these unseen states; 20% leaves room for
    # other BLAS builds, and a clone that had not learned the prior would be at ~100%.
    assert rms_error < 0.2 * rms_target, (rms_error, rms_target)
    with pytest.raises(ValueError, match="rollout_steps"):
        behaviour_clone(model, venv, prior, rollout_steps=1)


def test_critic_warm_up_moves_only_the_value_function(ppo_on_residual_env):
    model, _ = ppo_on_residual_env
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    warm_up_critic(model, 512)
    after = model.policy.state_dict()
    actor = [k for k in before if k.startswith(("mlp_extractor.policy_net", "action_net", "log_std"))]
    critic = [k for k in before if k.startswith(("mlp_extractor.value_net", "value_net"))]
    assert actor and critic
    assert all(bool((before[k] == after[k]).all()) for k in actor)
    assert any(not bool((before[k] == after[k]).all()) for k in critic)
    assert all(p.requires_grad for p in model.policy.parameters())  # unfrozen afterwards
