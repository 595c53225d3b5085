# DDPG hyperparameters by env id (see ppo.yml for the layout).
default:
  policy: MlpPolicy
  n_timesteps: 50000
  n_envs: 1
  normalize: false
  learning_rate: 0.001
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
