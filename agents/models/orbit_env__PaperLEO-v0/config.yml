env_id: orbit_env/PaperLEO-v0
seed: 0
n_timesteps: 3000000
vec_env: batched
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
shaping_towards: lambert
error_features: true
predicted_miss_features: true
log_std_init: -1.0
checkpoint_freq: 250000
env_kwargs:
  control_step: 30.0
  terminal_weight: 0.1
action_deadzone: 0.2
trained_on:
  kind: scenario
  name: paper-leo
  fingerprint: b1b4923ee657e4ccebd789080e2041bc87dfc29962d29fa76977e33f21b2137e
  control_step: 30.0
  fields:
    initial_state:
    - 6778.0
    - 0.0
    - 0.0
    - 0.0011314009553257084
    target_state:
    - 7378.0
    - 2.9496
    - 0.0
    - 0.0009962329724344766
    t_f: 2782.0188877374476
    thrust_limit: 0.0009806650000000001
    enforced:
    - true
    - true
    - true
    - true
    overrun: 0.0
    position_tolerance: 1.0
    velocity_tolerance: 0.001
    mu: 398600.4418
