"""PandaReach's nominal controller: resolved-rate reaching with a joint-velocity servo.

``v = sat(K_p (p_target - p_hand), v_max)`` (m/s), the joint velocity ``qd_ref = J^T (J
J^T + lambda^2 I)^-1 v`` (damped least squares on the hand's position Jacobian), scaled
so that ``|qd_ref_i| <= 0.8 V``, and the torque ``tau = M(q) K_d (qd_ref - qd) +
bias(q, qd)`` (Coriolis and damping; gravity is compensated by the arm), as a normalized
action ``tau / tau_max`` clipped to ``[-1, 1]``. It ignores the keep-outs: the shield's
job.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from safe_envs.panda.env import PandaReachEnv

__all__ = ["resolved_rate_policy"]

#: the hand's position gain, 1/s
POSITION_GAIN = 2.0
#: the hand's speed cap, m/s
HAND_SPEED = 0.25
#: the least-squares damping, m
DAMPING = 0.05
#: the joint-velocity servo's gain, 1/s
VELOCITY_GAIN = 20.0


def resolved_rate_policy(env: PandaReachEnv) -> Callable[[np.ndarray], np.ndarray]:
    """The reaching controller of ``env`` (reads the true state, ignores the observation)."""

    def policy(_obs: np.ndarray) -> np.ndarray:
        dyn = env.design.dynamics
        x = env.state
        n = dyn.n
        dyn.set_state(x)
        hand, jac, _ = dyn.point_terms(env.hand_body, env.hand_offset)
        error = env.target - hand
        v = POSITION_GAIN * error
        speed = float(np.linalg.norm(v))
        if speed > HAND_SPEED:
            v *= HAND_SPEED / speed
        qd_ref = jac.T @ np.linalg.solve(jac @ jac.T + DAMPING**2 * np.eye(3), v)
        cap = 0.8 * env.design.speed_limit
        qd_ref *= min(1.0, float(np.min(cap / np.maximum(np.abs(qd_ref), 1e-12))))
        tau = dyn.joint_inertia() @ (VELOCITY_GAIN * (qd_ref - x[n:])) + dyn.bias_torque()
        return np.clip(np.linalg.solve(dyn.actuators.B, tau), -1.0, 1.0)

    return policy
