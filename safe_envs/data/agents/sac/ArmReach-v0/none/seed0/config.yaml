algo: sac
env: safe_envs/ArmReach-v0
n_timesteps: null
seed: 0
n_envs: null
vec_env: dummy
shield: none
shield_kwargs: {}
env_kwargs: {}
hyperparams:
  policy_base: clf_cbf
log_folder: runs/study/clfcbf
eval_freq: 0
eval_episodes: 100
eval_both: false
progress: false
device: cpu
command: python -m train.sweep --envs safe_envs/ArmReach-v0 --shields none cbf --seeds
  0 1 2 --hyperparams policy_base:clf_cbf --eval-episodes 100 --workers 2 --log-folder
  runs/study/clfcbf
policy_base: null
residual_scale: null
shaping_weight: null
cost_limit: null
resolved_hyperparams:
  n_timesteps: 20000
  n_envs: 1
  normalize: false
  policy: MlpPolicy
  policy_base: clf_cbf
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
