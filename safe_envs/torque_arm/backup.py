"""TorqueArmReach's backup: the braking law, steered by a retreat under torque noise.

``qdd_k = -sat((qd_k - v_k(q)) / BRAKING_TIME, b)`` as a normalized torque
(:func:`_braking_torque`): without noise ``v = 0``, the braking law, which holds a
resting arm still; with noise ``v`` is the retreat velocity (:func:`_retreat_velocity`),
away from the constraints that are close. The env's docstring ("Safety", steps 3 and
4) says why, and what is checked instead of feasibility everywhere.
"""

from __future__ import annotations

import numpy as np

from safe_envs.spec import Array
from safe_envs.torque_arm.barriers import _Obstacles, _point_terms
from safe_envs.torque_arm.design import TorqueArmDesign
from safe_envs.torque_arm.params import (
    BRAKING_TIME,
    RETREAT_ANGLE,
    RETREAT_BARRIER_SHARE,
    RETREAT_DAMPING,
    RETREAT_RANGE,
    RETREAT_SPEED,
    RETREAT_SWEEPS,
)

__all__: list[str] = []


def _retreat_velocity(d: TorqueArmDesign, o: _Obstacles, q: Array) -> Array:
    """The backup's target joint velocity at the pose ``q``: away from what is close.

    Every cover-point clearance ``c_pj < RETREAT_RANGE`` (m) and every joint within
    ``RETREAT_ANGLE`` (rad) of its limit (``l_r = joint_limit -+ q_i``) is a row ``r``
    with the unit gradient ``u_r = grad l_r / |grad l_r|`` and the weight ``w_r = (1 -
    l_r / range)^2`` (0 beyond the range: the field is continuous in ``q``). The
    direction is the damped weighted least-squares solution of ``u_r . v = 1`` for
    every row, ``v = (sum_r w_r u_r u_r^T + RETREAT_DAMPING I)^-1 sum_r w_r u_r``,
    scaled by ``RETREAT_SPEED max_joint_speed`` and clipped (as a whole) to ``|v_k|
    <= RETREAT_SPEED max_joint_speed``, then projected onto the velocities at which
    every high-order barrier of the pose keeps at least half of its room ``k l_r``
    (:func:`_respect_barriers`). Zero far from every constraint and where every
    close row's gradient vanishes (a singular contact: there ``c`` has a local
    minimum); finite for every finite ``q``.
    """
    q = np.asarray(q, dtype=np.float64)
    n = d.n
    dist, grad, _, _, _ = _point_terms(d, o, q, np.zeros(n))
    eye = np.eye(n)[1:]
    lim = d.joint_limit
    values = np.concatenate([(dist - o.cover).reshape(-1), lim - q[1:], lim + q[1:]])
    grads = np.concatenate([grad.reshape(-1, n), -eye, eye])
    points = dist.size
    scale = np.full(values.size, RETREAT_ANGLE)
    scale[:points] = RETREAT_RANGE
    weight = np.clip(1.0 - values / scale, 0.0, 1.0) ** 2
    norm = np.sqrt(np.einsum("ri,ri->r", grads, grads))
    unit = grads / np.maximum(norm, 1e-9)[:, None]  # a vanishing gradient: a vanishing row
    lhs = np.einsum("r,ri,rj->ij", weight, unit, unit) + RETREAT_DAMPING * np.eye(n)
    v = np.linalg.solve(lhs, unit.T @ weight)
    cap = RETREAT_SPEED * d.max_joint_speed
    v = cap * v / max(1.0, float(np.max(np.abs(v))))
    v = np.where(np.isfinite(v), v, 0.0)
    return _respect_barriers(d, v, values, grads, cap)


def _respect_barriers(
    d: TorqueArmDesign, v: Array, values: Array, grads: Array, cap: float
) -> Array:
    """``v`` projected onto ``grad l_r . v >= -RETREAT_BARRIER_SHARE k max(l_r, 0)``.

    At ``qd = v`` every high-order barrier of the pose keeps ``psi_r = grad l_r . qd +
    k l_r >= (1 - RETREAT_BARRIER_SHARE) k l_r``: the retreat moves away from what is
    close without running the rest of the arm into a barrier further off. Every
    half-space holds ``0``; rows that cannot bind in the box ``|v_k| <= cap`` are left
    out. Hildreth's dual coordinate ascent gives the Euclidean projection; a final
    scaling by ``s in [0, 1]`` makes every row hold exactly and keeps the box.
    """
    room = RETREAT_BARRIER_SHARE * d.barrier_gain * np.maximum(values, 0.0)
    reach = cap * np.abs(grads).sum(axis=1)
    rows = np.flatnonzero((reach > room) & np.all(np.isfinite(grads), axis=1))
    if not rows.size:
        return v
    a, lo = grads[rows], -room[rows]
    norm2 = np.einsum("ri,ri->r", a, a)
    keep = norm2 > 1e-18
    a, lo, norm2 = a[keep], lo[keep], norm2[keep]
    u = v.copy()
    dual = np.zeros(lo.size)
    for _ in range(RETREAT_SWEEPS):
        moved = 0.0
        for r in range(lo.size):
            step = max(-dual[r], (lo[r] - a[r] @ u) / norm2[r])
            if step:
                dual[r] += step
                u = u + step * a[r]
                moved = max(moved, abs(step) * norm2[r])
        if moved <= 1e-15:
            break
    u = u / max(1.0, float(np.max(np.abs(u))) / cap)
    dots = a @ u
    short = dots < lo
    if np.any(short):  # the sweeps' remainder: scale toward 0, where every row holds
        u = u * float(np.min(np.clip(lo[short] / dots[short], 0.0, 1.0)))
    return np.where(np.isfinite(u), u, 0.0)


def _braking_torque(d: TorqueArmDesign, o: _Obstacles, x: Array) -> Array:
    """The backup: ``qdd_k = -sat((qd_k - v_k) / 0.1 s, b)`` as a normalized torque.

    With torque noise ``v`` is :func:`_retreat_velocity` (zero away from the
    constraints); without noise ``v = 0``, the braking law (it holds a resting arm
    still, a fixed point). Clipped to the spec's action box ``|u| <= s``. A batch of
    states ``(N, 2 n)`` gives ``(N, n)``.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 2:
        return np.stack([_braking_torque(d, o, row) for row in x])
    n = d.n
    q, qd = x[:n], x[n:]
    ahead = qd - _retreat_velocity(d, o, q) if d.torque_noise > 0 else qd
    qdd = -np.clip(ahead / BRAKING_TIME, -d.braking, d.braking)
    tau = d.dynamics.mass_matrix(q) @ qdd + d.dynamics.bias(q, qd)
    return np.clip(tau / d.max_torque, -d.action_bound, d.action_bound)
