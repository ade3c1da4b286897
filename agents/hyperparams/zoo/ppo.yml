# Written by `python -m agents.zoo` from ppo.yml; do not edit (edit ppo.yml, then rerun).
# rl-baselines3-zoo's format. Not carried: checkpoint_freq, vec_env, start_part_way, start_along (the zoo's own options).
# Train: python -m rl_zoo3.train --algo ppo --env ID --gym-packages orbit_env --conf-file agents/hyperparams/zoo/ppo.yml --env-kwargs (the entry's line below)

# --env-kwargs control_step:30.0 terminal_weight:0.1
orbit_env/PaperLEO-v0:
  n_envs: 8
  n_timesteps: 3000000.0
  policy: MlpPolicy
  learning_rate: lin_0.0003
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 1.0
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: dict(net_arch=[64, 64], log_std_init=-1.0)
  normalize: '{''norm_obs'': True, ''norm_reward'': False}'
  env_wrapper:
  - agents.wrappers.TargetDistanceShaping:
      weight: 1.0
      gamma: 1.0
      towards: lambert
  - agents.features.ErrorFeatures:
      predicted: true
  - agents.wrappers.DeadzoneActions:
      deadzone: 0.2

# --env-kwargs control_step:1.0 terminal_weight:0.1
orbit_env/PaperGEO-v0:
  n_envs: 8
  n_timesteps: 1000000.0
  policy: MlpPolicy
  learning_rate: lin_0.0003
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 1.0
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: dict(net_arch=[64, 64], log_std_init=-1.0)
  normalize: '{''norm_obs'': True, ''norm_reward'': False}'
  env_wrapper:
  - agents.wrappers.TargetDistanceShaping:
      weight: 1.0
      gamma: 1.0
      towards: coast
  - agents.features.ErrorFeatures:
      predicted: false
  - agents.wrappers.DeadzoneActions:
      deadzone: 0.05

# --env-kwargs control_step:10.0 terminal_weight:0.1
orbit_env/RandomLEO-v0:
  n_envs: 8
  n_timesteps: 5000000.0
  policy: MlpPolicy
  learning_rate: lin_0.0003
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 1.0
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: dict(net_arch=[64, 64], log_std_init=-1.0)
  normalize: '{''norm_obs'': True, ''norm_reward'': False}'
  env_wrapper:
  - agents.wrappers.TargetDistanceShaping:
      weight: 1.0
      gamma: 1.0
      towards: coast
  - agents.features.ErrorFeatures:
      predicted: true
