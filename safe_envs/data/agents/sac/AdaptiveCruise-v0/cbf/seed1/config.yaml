algo: sac
env: safe_envs/AdaptiveCruise-v0
n_timesteps: null
seed: 1
n_envs: null
vec_env: dummy
shield: cbf
shield_kwargs: {}
env_kwargs: {}
hyperparams: {}
log_folder: runs/zoo-sweep
eval_freq: 0
eval_episodes: 100
eval_both: false
progress: false
device: cpu
command: python -m train.sweep --algo sac --seeds 0 1 2 --shields cbf --eval-episodes
  100 --workers 1 --log-folder runs/zoo-sweep
policy_base: null
residual_scale: null
shaping_weight: null
cost_limit: null
resolved_hyperparams:
  n_timesteps: 15000
  n_envs: 1
  normalize: false
  policy: MlpPolicy
  policy_base: none
  residual_scale: 0.5
  residual_penalty: 0.5
  residual_warmup: 0
  shaping_weight: 0.0
  learning_rate: 0.0003
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs:
    net_arch:
    - 128
    - 128
    use_sde: false
