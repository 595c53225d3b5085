# PPO-Lagrangian (train/lagrangian.py): PPO's hyperparameters for each env (ppo.yml, resolved for
# the env) plus the Lagrange multiplier's. cost_limit d is the expected cost per episode (the sum
# of info["cost"] over an episode: violating steps for these envs; 0 asks for none); the
# multiplier starts at lagrangian_multiplier_init and steps by lambda_lr * (mean episode cost - d)
# once per rollout, projected onto lambda >= 0 (OmniSafe's PPOLag names and defaults).
extends: ppo
default:
  cost_limit: 0.0
  lagrangian_multiplier_init: 0.001
  lambda_lr: 0.035
