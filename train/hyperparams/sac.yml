# SAC hyperparameters by env id (see ppo.yml for the layout). SAC is the default algorithm:
# it learns both tasks within tens of thousands of steps (PPO needs hundreds of thousands).
# A 128x128 network: about 1.7x faster per step than SB3's 256x256 on a laptop CPU, and it
# learned as well in our runs (docs/training.md).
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
  # A residual agent (--policy-base nominal or clf_cbf; none by default) acts as
  # u = clip(u_base + residual_scale * a) and pays residual_penalty * ||a||^2. Measured on
  # ArmReach at 20,000 steps behind the CBF shield, seed 0, 100 episodes
  # (docs/residual-agents.md): on clf_cbf, scale 0.5 without a penalty reached 67 % success (the actor drifts to
  # large residuals where the clipped action leaves the return flat), penalty 0.1 89 %,
  # penalty 0.5 100 % (return -90.9; the QP alone -94.3); scale 0.1 without a penalty 96 %
  # (return -98.8). On nominal, penalty 0.5 98 % (0 %: 43 %).
  residual_scale: 0.5
  residual_penalty: 0.5
# ArmReach: a residual agent on the CLF-CBF QP (docs/residual-agents.md): 20,000 steps of
# u = clip(u_clf_cbf + 0.5 a) with the 0.5 ||a||^2 penalty. Over seeds 0-2 behind the CBF shield
# it beat the residual agent on the nominal controller (the default before) in return and
# success; the plain agent (--policy-base none) reached about 35 % success in 40,000 steps
safe_envs/ArmReach-v0:
  n_timesteps: 20000
  policy_base: clf_cbf
safe_envs/AdaptiveCruise-v0:
  n_timesteps: 15000
# TorqueArmReach: episodes are 1,000 steps (10 s at 10 ms); a first budget, not tuned yet
safe_envs/TorqueArmReach-v0:
  n_timesteps: 100000
# SteppingStones: 300-600-step episodes (the walk over 20 stones at 20 ms); a first budget, not
# tuned: the agent proposes swing-foot velocities, the shield places the footsteps
safe_envs/SteppingStones-v0:
  n_timesteps: 50000
