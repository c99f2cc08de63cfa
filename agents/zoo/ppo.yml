# RL Zoo (rl_zoo3) hyperparameters for PPO from scratch on the registered ids: the settings of
# train.py --base none (agents/ppo.py PPOConfig.from_scratch), for RL Zoo's own loop of
# gymnasium.make environments. The agent commands collective thrust, roll, pitch and yaw rate
# through the environment's attitude and rate loops, sees the observation without the absolute
# position plus the rotation matrix and body rates (uav_payload_env.wrappers.AgentView), and is
# rewarded 1 - tanh(|e| / 0.5 m) less small costs, with no termination penalty.
#
#   python -m rl_zoo3.train --algo ppo --env UAVPayloadHover-v0 --gym-packages uav_payload_env \
#       --conf-file agents/zoo/ppo.yml
#
# RL Zoo steps n_envs Python environments one after the other; train.py's native vector env is
# faster for the same settings (docs/training.md).
default: &default
  n_envs: 16
  n_timesteps: !!float 1e7
  policy: "MlpPolicy"
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0}"
  env_wrapper:
    - uav_payload_env.wrappers.AgentView
  env_kwargs:
    action_mode: attitude
    reward: bounded
  n_steps: 128
  batch_size: 2048
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-0.5, ortho_init=True, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

UAVPayloadHover-v0:
  <<: *default
  n_timesteps: !!float 5e6

UAVPayload-v0:
  <<: *default

UAVPayloadFigureEight-v0:
  <<: *default

UAVPayloadTurbulence-v0:
  <<: *default

UAVPayloadRandomized-v0:
  <<: *default
