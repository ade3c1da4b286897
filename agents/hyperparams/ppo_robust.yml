# PPO for model error (docs/perturbations.md, "The robust PPO"): the floor residual of
# ppo_residual.yml, on the floor tracked with a Kalman filter (residual_base: tracking_kf, the
# method floor_tracking_kf when the correction is zero), trained with the `realistic`
# perturbations drawn afresh every episode (domain randomization: J2, thruster magnitude and
# pointing errors, missed thrust, navigation noise, finite propellant).
#   python train.py --env orbit_env/PaperLEO-v0 --config agents/hyperparams/ppo_robust.yml --seeds 0-4 --log-dir runs/leo-robust
# Same keys and rules as ppo.yml (agents/config.py); the rest as ppo_residual.yml says why.

orbit_env/PaperLEO-v0:
  n_timesteps: 3000000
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
  # The filter estimates what the feedback alone can only answer late (J2, the thruster's bias,
  # the rising acceleration of a finite propellant): floor_tracking_kf holds 99 % of `realistic`
  # at 1.02 x the floor on this 10 s grid, the plain tracking 1 %.
  residual_base: tracking_kf
  residual_scale: 0.1
  # The dead zone (residual_deadzone): without it the throttle output wandered to +-0.1 (seed 0,
  # learning rates 3e-4 and 1e-4 on the filter before its propellant rate, 3e-4 after), which at
  # the filter's small thrusts in the coasts (a logit step of 1.4 quadruples a throttle of 0.01)
  # cost 1.067, 1.078 and 1.064 x the floor (the filter alone: 1.020 x) and missed by 2.3-2.7 m/s
  # in every `realistic` draw; within +-0.05 the base flies exactly (docs/perturbations.md,
  # "The robust PPO").
  residual_deadzone: 0.05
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
    perturbations: realistic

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
  residual_base: tracking_kf
  residual_scale: 0.1
  # The dead zone as on paper-leo. Without it (swept, 5 seeds: docs/sweeps/geo-robust-nodeadzone-seeds-0-4.md)
  # the learned correction paid under `realistic` (100 % of 100 draws at 0.9999-1.0002 x the
  # nominal floor, the filter alone 1.0015 x on this 1 s grid) but missed the nominal model on 3
  # of 5 seeds (1.00-1.22 m/s at t_f): it learned the rising acceleration every training draw has.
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
    perturbations: realistic
