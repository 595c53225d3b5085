"""ArmReach: a planar serial arm reaching a target while its end effector avoids obstacles.

The package re-exports what users import from ``safe_envs.arm_reach``.
"""

from safe_envs.arm_reach.env import ArmReachEnv
from safe_envs.arm_reach.nominal import ArmReachInverseKinematics, ArmReachReaching, two_link_ik
from safe_envs.arm_reach.params import (
    CERTIFIED_N_LINKS,
    COLLISION_MODES,
    CREVICE_SAFETY,
    LINKS_UNCERTIFIED,
    MAX_ABS_ANGLE,
    MAX_NOISE_RATIO,
    MAX_OBSTACLE_EXTENT,
    MAX_POINTS_PER_LINK,
    MAX_STEP_ANGLE,
    NOISE_MODES,
    RADIAL_SAFETY,
    SAMPLING_HITS,
    SAMPLING_TRIALS,
)
from safe_envs.arm_reach.reachability import (
    SHIPPED_ARM_LAYOUTS,
    arm_parameters,
    arm_problem,
    arm_table_name,
)
from safe_envs.arm_reach.vector import ArmReachVectorEnv
from safe_envs.arms.kinematics import forward_kinematics, jacobian, joint_positions

__all__ = [
    "CERTIFIED_N_LINKS",
    "COLLISION_MODES",
    "CREVICE_SAFETY",
    "LINKS_UNCERTIFIED",
    "MAX_ABS_ANGLE",
    "MAX_NOISE_RATIO",
    "MAX_OBSTACLE_EXTENT",
    "MAX_POINTS_PER_LINK",
    "MAX_STEP_ANGLE",
    "NOISE_MODES",
    "RADIAL_SAFETY",
    "SAMPLING_HITS",
    "SAMPLING_TRIALS",
    "SHIPPED_ARM_LAYOUTS",
    "ArmReachEnv",
    "ArmReachInverseKinematics",
    "ArmReachReaching",
    "ArmReachVectorEnv",
    "arm_parameters",
    "arm_problem",
    "arm_table_name",
    "forward_kinematics",
    "jacobian",
    "joint_positions",
    "two_link_ik",
]
