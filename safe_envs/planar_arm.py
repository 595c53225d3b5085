"""Planar serial-arm kinematics shared by the arm environments (chapter eq. 65).

Relative joint angles ``q`` (rad), link lengths ``a`` (m); absolute link angles
``theta_i = q_1 + .. + q_i``. Pure numpy, broadcasting over leading axes.
"""

from __future__ import annotations

import numpy as np

from safe_envs.spec import Array

__all__ = ["forward_kinematics", "jacobian", "joint_positions"]


def _angles(q: Array) -> tuple[Array, Array]:
    theta = np.cumsum(q, axis=-1)
    return np.cos(theta), np.sin(theta)


def forward_kinematics(q: Array, link_lengths: Array) -> Array:
    """End-effector position ``p(q) = sum_i a_i [cos(q_1+..+q_i), sin(q_1+..+q_i)]`` (eq. 65).

    Args:
        q: relative joint angles, shape ``(..., n)`` (rad).
        link_lengths: ``a``, shape ``(n,)`` (m).

    Returns:
        ``p``, shape ``(..., 2)`` (m).
    """
    c, s = _angles(np.asarray(q, dtype=np.float64))
    return np.stack([c @ link_lengths, s @ link_lengths], axis=-1)


def joint_positions(q: Array, link_lengths: Array) -> Array:
    """Base, every joint and the end effector, shape ``(..., n + 1, 2)`` (m)."""
    c, s = _angles(np.asarray(q, dtype=np.float64))
    xy = np.stack([np.cumsum(c * link_lengths, axis=-1), np.cumsum(s * link_lengths, axis=-1)], -1)
    base = np.zeros(xy.shape[:-2] + (1, 2))
    return np.concatenate([base, xy], axis=-2)


def jacobian(q: Array, link_lengths: Array) -> Array:
    """``J = dp/dq``, shape ``(..., 2, n)``.

    Column ``j`` is ``sum_{i>=j} a_i [-sin th_i, cos th_i]`` with ``th_i = q_1 + .. + q_i``.
    """
    c, s = _angles(np.asarray(q, dtype=np.float64))
    ac, as_ = c * link_lengths, s * link_lengths
    jx = -np.flip(np.cumsum(np.flip(as_, -1), -1), -1)
    jy = np.flip(np.cumsum(np.flip(ac, -1), -1), -1)
    return np.stack([jx, jy], axis=-2)
