# PPO hyperparameters keyed by Gymnasium id (plain mappings: nothing here is evaluated as code).
# Keys and the values each may hold: agents/config.py (_rules; allowed_keys() lists them); anything else is an error.
# Command-line overrides: python train.py --env ID --hyperparams learning_rate=1e-4 n_steps=512
# vec_env: batched (the paper scenarios below): the copies as one agents.vec_env.OrbitVecEnv with the
# shaping, features and normalization on arrays (agents/batched_wrappers.py; the same numbers as
# vec_env: dummy, a DummyVecEnv of single environments, ~3 x faster at these batch sizes).

orbit_env/PaperLEO-v0:
  # From scratch: nothing of the floor in its inputs, shaping or actions.
  n_timesteps: 3000000
  vec_env: batched
  n_envs: 8
  policy: MlpPolicy
  net_arch: [64, 64]
  learning_rate: 3.0e-4
  # Falling linearly to 0: with a constant rate seed 0 reached 1.0 km / 1.4 m/s at 1.1M steps
  # and wandered back out to 21 km by 1.7M.
  learning_rate_schedule: linear
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  # Undiscounted: every episode lasts t_f, the time to go is observed, and the objective is the
  # episode's total; with gamma = 1 the shaping below is exactly policy-invariant.
  gamma: 1.0
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  normalize_observations: true
  # Off: the rewards are O(1) per step already, and on GEO VecNormalize's reward scaling sent
  # every variant tried 40-60 km below the target (README, "How the learning problem is shaped").
  normalize_rewards: false
  # Potential-based shaping on the impulsive cost to go: minus the two-impulse Lambert delta-V from
  # the current state to the target at t_f, over dv_ref (agents/wrappers.py lambert_potential):
  # computed from the observation alone; a step that spends delta-V as the impulsive solution would
  # earns ~0. (The coast potential of the recipe before 2026-12-22, shaping_towards: coast, swamps
  # the fuel term by ~500 x at the start and taught expensive, radial first burns: docs/ppo.md.)
  shaping_weight: 1.0
  shaping_towards: lambert
  # The errors on a log scale in tolerance units, now and (predicted) at t_f if coasting
  # (agents/features.py): over the 2,400 s coast the current errors say little about the arrival.
  error_features: true
  predicted_miss_features: true
  # Outputs of magnitude below 0.2 coast exactly (the coasts cost nothing, as the floor's do).
  action_deadzone: 0.2
  log_std_init: -1.0
  checkpoint_freq: 250000
  # 30 s control steps: 93 decisions per episode (RK4 sub-steps keep the physics); the floor on
  # this grid is 0.340718 km/s, 0.014 % above the 1 s grid's. With 10 s steps the same recipe did
  # not land within the tolerance (docs/ppo.md, 2026-12-22).
  env_kwargs:
    control_step: 30.0
    terminal_weight: 0.1

orbit_env/PaperGEO-v0:
  n_timesteps: 1000000
  vec_env: batched
  n_envs: 8
  policy: MlpPolicy
  net_arch: [64, 64]
  learning_rate: 3.0e-4
  learning_rate_schedule: linear
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  # Undiscounted: every episode lasts t_f, the time to go is observed, and the objective is the
  # episode's total; with gamma = 1 the shaping below is exactly policy-invariant.
  gamma: 1.0
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  normalize_observations: true
  # Off: with VecNormalize's reward scaling every variant tried settled 40-60 km below GEO
  # (README, "How the learning problem is shaped"); the rewards are already O(1) per step.
  normalize_rewards: false
  # Potential-based shaping on the zero-effort miss: the terminal error the spacecraft would end
  # with if it coasted from here to t_f (agents/wrappers.py).
  shaping_weight: 1.0
  shaping_towards: coast
  # The errors on a log scale in tolerance units (agents/features.py); a narrower action noise.
  error_features: true
  # A narrow dead zone on the command's magnitude (0.2 left seed 0 1-2 km off: the last trims are small).
  action_deadzone: 0.05
  log_std_init: -1.0
  checkpoint_freq: 100000
  env_kwargs:
    control_step: 1.0
    terminal_weight: 0.1

orbit_env/RandomLEO-v0:
  # The paper-LEO recipe on the random circle-to-circle family; not yet trained or tuned.
  n_timesteps: 5000000
  n_envs: 8
  policy: MlpPolicy
  net_arch: [64, 64]
  learning_rate: 3.0e-4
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
  checkpoint_freq: 200000
  env_kwargs:
    control_step: 10.0
    terminal_weight: 0.1
