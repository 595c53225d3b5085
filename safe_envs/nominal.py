"""Simple reference (nominal) policies that act on observations, one per environment.

They ignore safety on purpose: they are the ``k(x)`` a safety filter corrects
(chapter eq. 9.33). Each is a callable ``policy(obs) -> action``.
"""

from __future__ import annotations

import numpy as np

from safe_envs.arm_reach import ArmReachEnv, jacobian
from safe_envs.cruise import AdaptiveCruiseEnv
from safe_envs.spec import Array

__all__ = ["ArmReachReaching", "CruiseSpeedTracking"]


class ArmReachReaching:
    """Damped least-squares task-space controller: drive ``p`` straight to the target.

    ``qdot = J^T (J J^T + lambda^2 I)^{-1} k_p (p_target - p)``, scaled to the
    action units and clipped to the box. A greedy controller: with the default
    layout its straight path runs through the obstacle (Figure 9.8).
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


class CruiseSpeedTracking:
    """Proportional speed tracking with drag compensation, blind to the lead car.

    ``F = F_r(v) + m k (v_d - v)``, expressed as a fraction of ``c m g`` and clipped.
    """

    def __init__(self, env: AdaptiveCruiseEnv, gain: float = 1.0) -> None:
        self.env, self.gain = env, gain

    def __call__(self, obs: Array) -> Array:
        """Action for one observation (the layout of :class:`AdaptiveCruiseEnv`)."""
        env = self.env
        v = float(obs[0]) * env.desired_speed
        force = env.resistance(v) + env.mass * self.gain * (env.desired_speed - v)
        u = force / (env.force_coefficient * env.mass * env.gravity)
        return np.array([np.clip(u, -1.0, 1.0)], dtype=np.float32)
