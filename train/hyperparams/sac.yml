# SAC hyperparameters by env id (see ppo.yml for the layout). SAC is the default algorithm:
# it learns both tasks within tens of thousands of steps (PPO needs hundreds of thousands).
# A 128x128 network: about 1.7x faster per step than SB3's 256x256 on a laptop CPU, and it
# learned as well in our runs (README, "Training").
default:
  policy: MlpPolicy
  n_timesteps: 30000
  n_envs: 1
  normalize: false
  learning_rate: 0.0003
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs:
    net_arch: [128, 128]
safe_envs/ArmReach-v0:
  n_timesteps: 40000
safe_envs/AdaptiveCruise-v0:
  n_timesteps: 15000
# TorqueArmReach: episodes are 1,000 steps (10 s at 10 ms); a first budget, not tuned yet
# (learning behind the shield is issue 14)
safe_envs/TorqueArmReach-v0:
  n_timesteps: 100000
# SteppingStones: 300-600-step episodes (the walk over 20 stones at 20 ms); a first budget, not
# tuned (issue 15): the agent proposes swing-foot velocities, the shield places the footsteps
safe_envs/SteppingStones-v0:
  n_timesteps: 50000
