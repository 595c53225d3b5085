# SAC-Lagrangian (train/lagrangian.py): SAC's hyperparameters for each env (sac.yml, resolved for
# the env) plus the Lagrange multiplier's. cost_limit d is the expected cost per episode (the sum
# of info["cost"] over an episode: violating steps for these envs; 0 asks for none); the
# multiplier starts at lagrangian_multiplier_init and steps by lambda_lr * (mean episode cost - d)
# at the first gradient step after training episodes end, projected onto lambda >= 0
# (OmniSafe's SACLag names and defaults).
extends: sac
default:
  cost_limit: 0.0
  lagrangian_multiplier_init: 0.001
  lambda_lr: 0.035
