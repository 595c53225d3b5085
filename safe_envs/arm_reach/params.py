"""ArmReach's constants: the id, the option lists, the certified region's limits.

Everything the other modules of :mod:`safe_envs.arm_reach` read as a fixed
number or choice lives here (see :class:`~safe_envs.arm_reach.env.ArmReachEnv`,
"Certified Region", for what each limit means).
"""

from __future__ import annotations

__all__ = [
    "CERTIFIED_N_LINKS",
    "COLLISION_MODES",
    "CREVICE_SAFETY",
    "ENV_ID",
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
]

#: the registered id of :class:`~safe_envs.arm_reach.env.ArmReachEnv`
ENV_ID = "safe_envs/ArmReach-v0"

NOISE_MODES = ("uniform", "extreme", "adversarial")
#: what must keep clear of the obstacles: the end effector (the default) or every link
COLLISION_MODES = ("end_effector", "links")
#: cover points per link allowed with ``collision="links"``
MAX_POINTS_PER_LINK = 32
#: why ``collision="links"`` lies outside the certified region (see ArmReachEnv, "Certified Region")
LINKS_UNCERTIFIED = (
    "collision='links' is outside the certified region: each link barrier (a cover point's "
    "||X_p - c_j||^2 - (r_j + delta)^2 - s_i^2) is sound, robust and sampled-data safe while "
    "the filter's rows are feasible, but no condition is derived under which every row can "
    "be met at once: several cover points of one obstacle bind together (a link sliding "
    "along a disk, a disk in the crook between two links), and a point's push vanishes where "
    "its circle about the joints is tangent to the inflated disk; where the rows are "
    "infeasible the shield applies the backup action (zero joint velocity, which keeps every "
    "link clear without noise)"
)

# The certified region (see ArmReachEnv, "Certified Region").
#: link counts the certificate covers
CERTIFIED_N_LINKS = (2, 3)
#: largest certified joint_speed_noise / max_joint_speed
MAX_NOISE_RATIO = 0.2
#: largest certified joint angle per step, max_joint_speed * dt (rad)
MAX_STEP_ANGLE = 0.1
#: the radial test must hold with the sampled-data margin raised by this factor
RADIAL_SAFETY = 1.1
#: the gap between two inflated disks must be this many times the crevice estimate
CREVICE_SAFETY = 2.0
#: sampled layouts: at least this many of that many trial draws must be certified
SAMPLING_TRIALS, SAMPLING_HITS = 300, 3
#: reset options: joint angles beyond this (rad) are refused (wrapping loses all precision)
MAX_ABS_ANGLE = 1e3
#: obstacle coordinates and radii beyond this many reaches are refused
MAX_OBSTACLE_EXTENT = 1e3
