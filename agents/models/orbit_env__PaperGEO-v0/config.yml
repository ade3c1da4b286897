env_id: orbit_env/PaperGEO-v0
seed: 0
n_timesteps: 1000000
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
shaping_towards: coast
error_features: true
action_deadzone: 0.05
log_std_init: -1.0
checkpoint_freq: 100000
env_kwargs:
  control_step: 1.0
  terminal_weight: 0.1
trained_on:
  kind: scenario
  name: paper-geo
  fingerprint: 637547f597628163bc0627531d97e627d34d3298e3c5f487f738c12140142026
  control_step: 1.0
  fields:
    initial_state:
    - 42164.0
    - 3.141592653589793
    - 0.0
    - 4.04763e-05
    target_state:
    - 42164.0
    - 3.1634616291172817
    - 0.0
    - 7.292159861796045e-05
    t_f: 200.0
    thrust_limit: 0.00980665
    enforced:
    - true
    - false
    - true
    - true
    overrun: 0.0
    position_tolerance: 1.0
    velocity_tolerance: 0.001
    mu: 398600.4418
