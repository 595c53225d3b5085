"""TorqueArmReach's parameters: the option lists and the constants of its certified region.

See :class:`~safe_envs.torque_arm.TorqueArmReachEnv`, "Safety" and "Certified Region", for
what each constant bounds.
"""

from __future__ import annotations

NOISE_MODES = ("uniform", "extreme", "adversarial")
COLLISION_MODES = ("links", "end_effector")
MASS_MODELS = ("rod", "point")

# The certified region (see TorqueArmReachEnv, "Certified Region").
#: link counts the certificate covers
CERTIFIED_N_LINKS = (2, 3, 4)
#: the collision modes of the certified region (the tip alone is not: class docstring)
CERTIFIED_COLLISION = ("links",)
#: largest certified torque_noise / max_torque (per joint)
MAX_NOISE_RATIO = 0.1
#: the braking deceleration is this fraction of the largest one the torque budget allows
BRAKING_FRACTION = 0.9
#: the noise may undo at most this share of the braking deceleration (the backup's margin)
NOISE_BRAKING_SHARE = 0.5
#: one period of full torque may change a joint speed by at most this many speed limits
MAX_SPEED_STEP = 0.75
#: sampled bounds (inverse mass matrix, accelerations) are raised by this factor
SAMPLED_BOUND_SAFETY = 1.25
#: the backup's braking law decelerates like qd / BRAKING_TIME (s), at most b
BRAKING_TIME = 0.1
#: the backup's retreat: its speed (fraction of max_joint_speed) along the retreat direction
RETREAT_SPEED = 0.1
#: a cover point within this clearance (m) of an obstacle's cover circle steers the retreat
RETREAT_RANGE = 0.1
#: a joint within this angle (rad) of its limit steers the retreat
RETREAT_ANGLE = 0.2
#: the damping of the retreat's weighted least squares
RETREAT_DAMPING = 0.05
#: the retreat may spend at most this share of every high-order barrier's room ``k c``
RETREAT_BARRIER_SHARE = 0.5
#: sweeps of the retreat's projection onto the barriers' half-spaces (Hildreth's method)
RETREAT_SWEEPS = 60
#: speed caps (fractions of the speed limit) of the sampled jerk table
JERK_CAPS = (0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.25, 1.5)
#: integration: RK4 sub-steps of at most this many seconds
MAX_SUBSTEP = 0.005
