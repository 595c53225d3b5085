# A2C hyperparameters by env id (see ppo.yml for the layout).
default:
  policy: MlpPolicy
  n_timesteps: 100000
  n_envs: 4
  normalize: true
  n_steps: 8
  learning_rate: 0.0007
  gamma: 0.99
  gae_lambda: 1.0
  ent_coef: 0.0
