"""TorqueArmReach's acceptance test of the layouts an episode samples at reset.

The draw is the one both arms share (:mod:`safe_envs.arms.layout`: a target
reachable and away from the start, the first obstacle on the straight end-effector
path to it); the torque arm accepts (:func:`_layout_accepted`) a layout in the
certified region, the target clear of every obstacle, the start pose in the certified
set with a margin and the target pose (reached by damped least squares from the start)
with every link clear and every joint inside its limit.
"""

from __future__ import annotations

import numpy as np

from safe_envs.arms.kinematics import forward_kinematics, jacobian
from safe_envs.spec import Array
from safe_envs.torque_arm.barriers import _obstacles
from safe_envs.torque_arm.design import TorqueArmDesign
from safe_envs.torque_arm.region import _layout_reasons, _start_certified

__all__: list[str] = []


def _reach_pose(lengths: Array, q0: Array, target: Array) -> Array:
    """Damped least squares from ``q0`` to ``target`` (the pose the nominal heads for)."""
    q = q0.copy()
    for _ in range(200):
        err = target - forward_kinematics(q, lengths)
        if np.hypot(*err) < 1e-4:
            break
        jac = jacobian(q, lengths)
        q = q + jac.T @ np.linalg.solve(jac @ jac.T + 0.01 * np.eye(2), 0.5 * err)
    return q


def _layout_accepted(d: TorqueArmDesign, q0: Array, target: Array, arr: Array) -> bool:
    """Whether a drawn layout suits an episode from the start pose ``q0`` (module docstring).

    In the certified region (obstacles clear of the base), the target ``0.1 L`` beyond
    every obstacle's clearance, every cover point of the start ``0.1 L`` and of the
    target pose ``0.05 L`` outside its inflated radius, the target pose's joints ``0.1``
    rad inside their limits.
    """
    L = d.reach
    if _layout_reasons(d, arr):
        return False
    dist_t = np.hypot(*(arr[:, :2] - target).T)
    if np.any(dist_t < arr[:, 2] + d.clearance + 0.1 * L):
        return False
    obstacles = _obstacles(d, arr)
    if not _start_certified(d, obstacles, q0, 0.1 * L):
        return False
    goal = _reach_pose(d.lengths, q0, target)
    return _start_certified(d, obstacles, goal, 0.05 * L) and not np.any(
        np.abs(goal[1:]) > d.joint_limit - 0.1
    )
