# PPO hyperparameters by env id (the `default` entry applies to every env; an env entry overrides).
# n_timesteps is the default training budget; run keys (n_timesteps, n_envs, normalize, policy,
# and the residual-agent and shaping keys of train.config.LEARNING_DEFAULTS) are read by train/,
# the rest are stable_baselines3.PPO constructor arguments.
default:
  policy: MlpPolicy
  n_timesteps: 100000
  n_envs: 4
  normalize: true
  n_steps: 512
  batch_size: 128
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: 0.0003
  clip_range: 0.2
safe_envs/ArmReach-v0:
  n_timesteps: 150000
safe_envs/AdaptiveCruise-v0:
  n_timesteps: 100000
# TorqueArmReach: a first budget, not tuned yet
safe_envs/TorqueArmReach-v0:
  n_timesteps: 300000
# SteppingStones: a first budget, not tuned
safe_envs/SteppingStones-v0:
  n_timesteps: 200000
