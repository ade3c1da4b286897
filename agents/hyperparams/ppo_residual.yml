# PPO as a residual on the minimum-fuel floor (docs/ppo.md, "PPO as a residual on the floor"):
# the policy corrects the floor's planned thrust of each step (action_mode: floor_residual) and
# sees, beside the usual errors, where flying the rest of the plan from here would end
# (plan_miss_features). Its ΔV starts at the floor's and what it learns is the feedback; a
# separate method from the plain recipes of ppo.yml, which learn the maneuver from nothing.
#   python train.py --env orbit_env/PaperLEO-v0 --config agents/hyperparams/ppo_residual.yml --seed 0 --log-dir runs/leo-res0
# Same keys and rules as ppo.yml (agents/config.py).

orbit_env/PaperLEO-v0:
  n_timesteps: 3000000
  # Many copies and large batches on the batched env: ~12k env-steps/s per run, two runs sharing
  # this project's 2 cores (3M steps in ~4 min).
  vec_env: batched
  n_envs: 256
  policy: MlpPolicy
  net_arch: [64, 64]
  learning_rate: 3.0e-4
  learning_rate_schedule: linear
  n_steps: 64
  batch_size: 4096
  n_epochs: 4
  gamma: 1.0
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  normalize_observations: true
  normalize_rewards: false
  action_mode: floor_residual
  # The correction applies to the floor tracked with feedback (the method floor_tracking), not to
  # the open-loop plan: the feedback undoes what exploration and the policy's own errors do to
  # the arrival, so the deterministic flight ends within metres (5/5 seeds; on the plan: 3/5).
  residual_base: tracking
  # Steering corrections up to 0.1 pi rad; the throttle correction spans off to full in logit space.
  residual_scale: 0.1
  # Narrow exploration: the noise spreads the arrival by ~9 km at std e^-3 (docs/ppo.md). One
  # per output ([throttle, steering]) is allowed; [-5.0, -4.0] was swept and did not do better.
  log_std_init: -4.0
  # Shaping on the plan miss: constant along the floor, so each step is credited with what its
  # correction did to the predicted arrival.
  shaping_weight: 1.0
  shaping_towards: plan
  error_features: true
  predicted_miss_features: true
  plan_miss_features: true
  checkpoint_freq: 100000
  env_kwargs:
    control_step: 10.0
    terminal_weight: 0.1

orbit_env/PaperGEO-v0:
  n_timesteps: 1000000
  vec_env: batched
  n_envs: 256
  policy: MlpPolicy
  net_arch: [64, 64]
  learning_rate: 3.0e-4
  learning_rate_schedule: linear
  n_steps: 64
  batch_size: 4096
  n_epochs: 4
  gamma: 1.0
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  normalize_observations: true
  normalize_rewards: false
  action_mode: floor_residual
  residual_base: tracking
  residual_scale: 0.1
  # A dead zone on the policy's output (residual_deadzone): within 0.05 of zero it flies the base
  # exactly, and the base (the tracking) is already the floor here. Without it the policy's mean
  # wanders by its gradient noise and the seeds paid 1.6e-4 to 8.1e-4 km/s; swept over 5 seeds
  # (docs/ppo.md): 0.03 left 2 of 5 above sliding_mode_strict, 0.05 and 0.1 none.
  residual_deadzone: 0.05
  log_std_init: -4.0
  shaping_weight: 1.0
  shaping_towards: plan
  error_features: true
  plan_miss_features: true
  checkpoint_freq: 100000
  env_kwargs:
    control_step: 1.0
    terminal_weight: 0.1

orbit_env/RandomLEO-v0:
  # One policy for the random-leo family: the residual on each member's floor tracking, trained
  # on a finite training set (train_members: its floors are solved before training, ~4 s each)
  # and scored on the family's held-out test split.
  n_timesteps: 3000000
  vec_env: batched
  n_envs: 256
  train_members: 32
  policy: MlpPolicy
  net_arch: [64, 64]
  learning_rate: 3.0e-4
  learning_rate_schedule: linear
  n_steps: 64
  batch_size: 4096
  n_epochs: 4
  gamma: 1.0
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  normalize_observations: true
  normalize_rewards: false
  action_mode: floor_residual
  residual_base: tracking
  residual_scale: 0.1
  log_std_init: -4.0
  shaping_weight: 1.0
  shaping_towards: plan
  error_features: true
  predicted_miss_features: true
  plan_miss_features: true
  checkpoint_freq: 100000
  env_kwargs:
    control_step: 10.0
    terminal_weight: 0.1
