env_id: orbit_env/RandomLEO-v0
seed: 0
n_timesteps: 3000000
vec_env: batched
n_envs: 256
train_members: 32
policy: MlpPolicy
net_arch:
- 64
- 64
learning_rate: 0.0003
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
trained_on:
  kind: family
  name: random-leo
  fingerprint: 6e760301e4cc41d2e6ae732be69fc3c570c33a1466ee79361d8fa315208e976e
  control_step: 10.0
  fields:
    radius_range:
    - 6700.0
    - 7000.0
    final_radius_range:
    - 7100.0
    - 7500.0
    angle_range:
    - 2.8
    - 3.05
    time_factor_range:
    - 0.97
    - 1.03
    max_impulsive_ratio: 1.5
    max_burn_fraction: 0.25
    thrust_limit: 0.0009806650000000001
    position_tolerance: 1.0
    velocity_tolerance: 0.001
    mu: 398600.4418
