env_id: orbit_env/PaperLEO-v0
seed: 3
n_timesteps: 3000000
n_envs: 8
policy: MlpPolicy
net_arch:
- 64
- 64
learning_rate: 0.0003
learning_rate_schedule: linear
n_steps: 512
batch_size: 256
n_epochs: 10
gamma: 1.0
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
normalize_observations: true
normalize_rewards: false
shaping_weight: 1.0
shaping_towards: coast
error_features: true
predicted_miss_features: true
log_std_init: -1.0
checkpoint_freq: 100000
env_kwargs:
  control_step: 10.0
  terminal_weight: 0.1
