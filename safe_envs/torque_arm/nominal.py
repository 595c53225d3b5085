"""The reaching controllers of TorqueArmReach: computed torque on a route, and Sontag's CLF."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from safe_envs.arms.kinematics import forward_kinematics, jacobian
from safe_envs.arms.planning import RouteFollower
from safe_envs.spec import Array
from safe_envs.torque_arm.dynamics import _drift_of, _input_matrix_of
from safe_envs.torque_arm.params import CLF_HORIZON

if TYPE_CHECKING:
    from safe_envs.torque_arm.env import TorqueArmReachEnv

__all__ = ["ClfReaching", "ComputedTorqueReaching"]


class ComputedTorqueReaching:
    """Computed-torque reaching along a planned joint-space route (the nominal controller).

    A joint-velocity reference ``qd_ref``, tracked by computed torque ``tau =
    M(q) k_d (qd_ref - qd) + C qd + N + D qd`` (the model inverted exactly),
    normalized by ``max_torque`` and clipped to the box. The reference:

    - with ``route=True`` (the default), towards the next waypoint of a
      joint-space route from :class:`safe_envs.arms.planning.RouteFollower` (a
      wavefront planner over the joint grid, replanned each episode), at
      ``speed_fraction`` of the joint-speed limit. The planner reads the obstacle
      disks from the observation and keeps ``route_margin`` (default: the
      env's ``clearance``) from them; it knows neither the cover of the links,
      nor the braking the barriers demand, nor the torque limits, so its routes
      graze the constraint boundary: unshielded the arm violates in most
      episodes; behind the shield it is held off, and when it has come less
      than ``progress`` (rad) closer to its waypoint in ``patience`` steps it
      replans from where it stands with a margin larger by ``margin_step`` (m,
      at most three times);
    - past the route's end (or without a route), or with ``route=False`` (blind
      to the obstacles, greedy: the straight path runs into the obstacle placed
      on it and, behind a shield, stalls against it), the damped-least-squares
      task-space reference ``qd_ref = J^T (J J^T + lambda^2 I)^{-1} k_p (p_target
      - p)``, capped at the same speed.

    It reads only the observation (joint angles and speeds, target, obstacles).
    """

    def __init__(
        self,
        env: TorqueArmReachEnv,
        gain: float = 2.0,
        damping_gain: float = 12.0,
        damping: float = 0.1,
        speed_fraction: float = 1.0,
        route: bool = True,
        route_margin: float | None = None,
        patience: int = 20,
        progress: float = 0.04,
        margin_step: float = 0.25,
    ) -> None:
        self.env = env
        self.gain, self.damping_gain, self.damping = gain, damping_gain, damping
        self.speed_fraction = speed_fraction
        margin = env.clearance if route_margin is None else float(route_margin)
        self.follower = (
            RouteFollower(
                env.design.lengths,
                env.joint_limit,
                margin=margin,
                patience=patience,
                progress=progress,
                margin_step=margin_step,
                max_margin=margin + 3 * margin_step,
            )
            if route
            else None
        )

    def __call__(self, obs: Array) -> Array:
        """Action for one observation (the layout of :class:`TorqueArmReachEnv`)."""
        env = self.env
        d = env.design
        n = env.n_links
        obs = np.asarray(obs, dtype=np.float64)
        q = np.arctan2(obs[n : 2 * n], obs[:n])
        qd = obs[2 * n : 3 * n] * d.speed
        target = obs[3 * n : 3 * n + 2]
        error = -obs[3 * n + 2 : 3 * n + 4]  # p_target - p
        cap = self.speed_fraction * float(np.min(d.speed))
        qd_ref = None
        if self.follower is not None:
            disks = obs[3 * n + 4 :].reshape(-1, 4)
            centers = disks[:, :2] + (target - error)
            qd_ref = self.follower.reference(q, target, centers, disks[:, 2], cap)
        if qd_ref is None:
            jac = jacobian(q, d.lengths)
            jjt = jac @ jac.T + self.damping**2 * np.eye(2)
            qd_ref = jac.T @ np.linalg.solve(jjt, self.gain * error)
            scale = np.max(np.abs(qd_ref)) / cap
            if scale > 1.0:
                qd_ref = qd_ref / scale
        qdd = self.damping_gain * (qd_ref - qd)
        tau = env.dynamics.mass_matrix(q) @ qdd + env.dynamics.bias(q, qd)
        return np.clip(tau / d.max_torque, -1.0, 1.0).astype(np.float32)


class ClfReaching:
    r"""Model-based reaching by Sontag's universal formula (eq. 9.26), blind to the obstacles.

    The task CLF of the spec, ``V(x) = ||p(q + T_c qd) - p_target||^2`` (the
    end effector of the pose the arm would coast to in ``T_c = 0.5`` s; it has
    relative degree one under torque), and the torque

        u = -(L_f V + gamma V + sqrt((L_f V + gamma V)^2 + |L_g V|^4)) / |L_g V|^2 L_g V^T,

    clipped to the box: a computed-torque controller (it inverts the model
    ``M(q)``, Coriolis, gravity and friction through ``f`` and ``g``) that
    decreases ``V`` at least at the rate ``gamma V`` where the box allows. It reads
    only the observation (joint angles, speeds and the target). Greedy: it drives
    the links straight through the obstacle placed on the way.
    """

    def __init__(self, env: TorqueArmReachEnv, gamma: float = 1.0) -> None:
        self.env, self.gamma = env, float(gamma)

    def __call__(self, obs: Array) -> Array:
        """Action for one observation (the layout of :class:`TorqueArmReachEnv`)."""
        d = self.env.design
        n = d.n
        obs = np.asarray(obs, dtype=np.float64)
        q = np.arctan2(obs[n : 2 * n], obs[:n])
        qd = obs[2 * n : 3 * n] * d.speed
        target = obs[3 * n : 3 * n + 2]
        x = np.concatenate([q, qd])
        look = q + CLF_HORIZON * qd
        e = forward_kinematics(look, d.lengths) - target
        gq = 2 * jacobian(look, d.lengths).T @ e
        grad = np.concatenate([gq, CLF_HORIZON * gq])
        a = float(grad @ _drift_of(d.dynamics, x)) + self.gamma * float(e @ e)
        b = grad @ _input_matrix_of(d.dynamics, d.max_torque, x)
        bb = float(b @ b)
        if bb <= 1e-12:
            return np.zeros(n, dtype=np.float32)
        u = -(a + math.sqrt(a * a + bb * bb)) / bb * b
        return np.clip(u, -1.0, 1.0).astype(np.float32)
