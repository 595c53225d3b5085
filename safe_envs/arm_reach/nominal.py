"""ArmReach's nominal controllers: Problem 3's inverse kinematics and a task-space reacher.

Both read the observation only (the layout of
:class:`~safe_envs.arm_reach.env.ArmReachEnv`); the env is seen here as a type.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from safe_envs.arms.kinematics import jacobian
from safe_envs.spec import Array

if TYPE_CHECKING:
    from safe_envs.arm_reach.env import ArmReachEnv

__all__ = ["ArmReachInverseKinematics", "ArmReachReaching", "two_link_ik"]


def two_link_ik(target: Array, a1: float, a2: float) -> Array:
    """Joint angles that put a 2-link end effector on ``target`` (chapter eq. 61).

    ``theta_2 = -arccos((r^2 - a1^2 - a2^2) / (2 a1 a2))`` and
    ``theta_1 = arccos((a1^2 + r^2 - a2^2) / (2 a1 r)) + atan2(y, x)`` with
    ``r = ||target||``: the chapter's branch (the elbow on the side of
    increasing ``theta_1``). Eq. 61 prints ``theta_2`` with the opposite sign,
    which does not satisfy eq. 65 together with its ``theta_1``; this pair does
    (tested). Targets outside the workspace are projected onto its boundary.
    """
    x, y = float(target[0]), float(target[1])
    r = float(np.clip(np.hypot(x, y), abs(a1 - a2) + 1e-9, a1 + a2 - 1e-9))
    c2 = np.clip((r * r - a1 * a1 - a2 * a2) / (2 * a1 * a2), -1.0, 1.0)
    c1 = np.clip((a1 * a1 + r * r - a2 * a2) / (2 * a1 * r), -1.0, 1.0)
    return np.array([np.arccos(c1) + np.arctan2(y, x), -np.arccos(c2)])


class ArmReachInverseKinematics:
    """Practice Problem 3: inverse kinematics plus a proportional joint controller (2 links).

    ``e = theta_des - theta`` (eq. 62, wrapped to ``[-pi, pi)``) and
    ``qdot = K e`` with ``K = diag(k_1, k_2) > 0``: ``edot = -K e``, so the error
    decays exponentially. (Eq. 63 writes ``edot = +u``; with the chapter's
    ``u = -K e`` that would diverge, so the sign is the stabilising one here.)
    Scaled to action units and clipped to the box.
    """

    def __init__(self, env: ArmReachEnv, gains: tuple[float, float] = (2.0, 2.0)) -> None:
        if env.n_links != 2:
            raise ValueError(
                f"ArmReachInverseKinematics is the 2-link controller of Problem 3; this arm has "
                f"{env.n_links} links (use ArmReachReaching for n links)"
            )
        self.a1, self.a2 = env.link_lengths
        self.speed = env.max_joint_speed
        self.gains = np.asarray(gains, dtype=np.float64)

    def __call__(self, obs: Array) -> Array:
        """Action for one observation (the layout of :class:`ArmReachEnv`)."""
        q = np.arctan2(obs[2:4], obs[:2])
        target = np.asarray(obs[4:6], dtype=np.float64)
        error = two_link_ik(target, self.a1, self.a2) - q
        error = (error + np.pi) % (2 * np.pi) - np.pi
        return np.clip(self.gains * error / self.speed, -1.0, 1.0).astype(np.float32)


class ArmReachReaching:
    """Damped least-squares task-space controller: drive ``p`` straight to the target.

    ``qdot = J^T (J J^T + lambda^2 I)^{-1} k_p (p_target - p)``, scaled to the
    action units and clipped to the box. A greedy controller: with the default
    layout its straight path runs through the obstacle (Figure 9.8). The env's
    :meth:`~ArmReachEnv.nominal_policy`.
    """

    def __init__(self, env: ArmReachEnv, gain: float = 2.0, damping: float = 0.1) -> None:
        self.n = env.n_links
        self.lengths = np.asarray(env.link_lengths)
        self.speed = env.max_joint_speed
        self.gain, self.damping = gain, damping

    def __call__(self, obs: Array) -> Array:
        """Action for one observation (the layout of :class:`ArmReachEnv`)."""
        n = self.n
        q = np.arctan2(obs[n : 2 * n], obs[:n])
        error = -np.asarray(obs[2 * n + 2 : 2 * n + 4], dtype=np.float64)  # p_target - p
        jac = jacobian(q, self.lengths)
        jjt = jac @ jac.T + self.damping**2 * np.eye(2)
        qdot = jac.T @ np.linalg.solve(jjt, self.gain * error)
        return np.clip(qdot / self.speed, -1.0, 1.0).astype(np.float32)
