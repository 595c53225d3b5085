"""Planar serial-arm kinematics shared by the arm environments (chapter eq. 65).

Relative joint angles ``q`` (rad), link lengths ``a`` (m); absolute link angles
``theta_i = q_1 + .. + q_i``. Pure numpy, broadcasting over leading axes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safe_envs.spec import Array

__all__ = [
    "cover_points",
    "forward_kinematics",
    "jacobian",
    "joint_positions",
    "point_clearance_terms",
    "segment_clearances",
]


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


def segment_clearances(
    q: Array, link_lengths: Array, centers: Array, radii: Array, links: bool = True
) -> tuple[Array, Array, Array]:
    """Distance from each link segment (or only the end effector) to each disk, and its gradient.

    ``c_ij(q) = min_{t in [0, 1]} ||A_i + t (B_i - A_i) - C_j|| - R_j`` for link
    ``i`` from joint ``A_i`` to joint ``B_i``; with ``links=False`` only the
    end effector (``t = 1`` of the last link) counts. The distance to a segment
    (a convex set) is continuously differentiable outside it, with gradient
    ``dc_ij/dq_k = n_ij . perp(P_ij - joint_k)`` for ``k <= i`` (``P_ij`` the
    closest point, ``n_ij`` the unit vector from ``C_j`` to it, ``perp(x, y) =
    (-y, x)``) and zero for ``k > i``.

    Args:
        q: joint angles ``(n,)``.
        link_lengths: ``(n,)``.
        centers: disk centres ``(k, 2)``.
        radii: ``R_j`` ``(k,)`` (obstacle radius plus clearance).
        links: every link (``True``) or only the end effector.

    Returns:
        ``(c, grad, distance)``: ``c`` of shape ``(L, k)`` with ``L = n`` links (or 1),
        ``grad`` ``(L, k, n)``, and the centre distances ``||P_ij - C_j||`` ``(L, k)``.
    """
    joints = joint_positions(q, link_lengths)  # (n + 1, 2)
    n = joints.shape[0] - 1
    if links:
        start, end = joints[:-1], joints[1:]
        index = np.arange(n)
    else:
        start, end = joints[-1:], joints[-1:]
        index = np.array([n - 1])
    seg = end - start  # (L, 2)
    rel = centers[None, :, :] - start[:, None, :]  # (L, k, 2)
    length_sq = np.einsum("ld,ld->l", seg, seg)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(
            length_sq[:, None] > 0, np.einsum("lkd,ld->lk", rel, seg) / length_sq[:, None], 0.0
        )
    t = np.clip(t, 0.0, 1.0)
    closest = start[:, None, :] + t[..., None] * seg[:, None, :]  # (L, k, 2)
    diff = closest - centers[None, :, :]
    dist = np.sqrt(np.einsum("lkd,lkd->lk", diff, diff))
    normal = diff / np.maximum(dist, 1e-300)[..., None]
    # lever arms from every joint to every closest point: (L, k, n, 2)
    arm = closest[:, :, None, :] - joints[None, None, :-1, :]
    grad = normal[..., None, 0] * -arm[..., 1] + normal[..., None, 1] * arm[..., 0]
    mask = np.arange(n)[None, :] <= index[:, None]  # joint k moves link i iff k <= i
    grad = grad * mask[:, None, :]
    return dist - radii[None, :], grad, dist


def cover_points(link_lengths: Array, per_link: int) -> tuple[Any, Array, Array]:
    """Points ``(link i, fraction t)`` that cover every link, and the chord half-length.

    Each link gets ``per_link`` points at ``t = 1/m, 2/m, .., 1`` (the link's
    start is the previous link's end; the base never moves). If every point
    keeps distance ``sqrt(R^2 + s_i^2)`` from a centre, with ``s_i = a_i / (2 m)``
    half the spacing on link ``i``, the whole segment keeps ``R``: a chord of
    length ``2 s`` whose ends lie outside the circle of radius ``sqrt(R^2 + s^2)``
    cannot enter the circle of radius ``R``.

    Returns:
        ``(link index (P,), fraction (P,), half-spacings (n,))``.
    """
    a = np.asarray(link_lengths, dtype=np.float64)
    n = a.shape[0]
    link = np.repeat(np.arange(n), per_link)
    frac = np.tile(np.arange(1, per_link + 1) / per_link, n)
    return link, frac, a / (2 * per_link)


def point_clearance_terms(
    q: Array, qd: Array, link_lengths: Array, link: Array, frac: Array, centers: Array
) -> tuple[Array, Array, Array, Array, Array]:
    """Distances of cover points to centres with their joint-space gradient and Hessian action.

    For the point ``X = J_i + t a_i e(theta_i)`` of link ``i`` and centre ``C``:
    ``d = ||X - C||``, ``n = (X - C) / d``, ``dX/dq_a = perp(X - J_a)`` for joints
    ``a <= i`` (``J_a`` the position of joint ``a``) and ``d^2 X / dq_a dq_b =
    -(X - J_max(a, b))``, so ``grad d = G^T n`` and ``(hess d) qd = G^T (I - n
    n^T) G qd / d - [sum_b qd_b n . (X - J_max(a, b))]_a``.

    Returns:
        ``(d (P, k), grad (P, k, n), hess_qd (P, k, n), point speed |G qd| (P,), G (P, 2, n))``
        with ``G = dX/dq`` the points' Jacobians.
    """
    joints = joint_positions(q, link_lengths)  # (n + 1, 2)
    n = joints.shape[0] - 1
    theta = np.cumsum(q)
    e = np.stack([np.cos(theta), np.sin(theta)], -1)  # (n, 2)
    points = joints[link] + (frac * np.asarray(link_lengths)[link])[:, None] * e[link]  # (P, 2)
    rel = points[:, None, :] - joints[None, :n, :]  # X - J_a, (P, n, 2)
    mask = np.arange(n)[None, :] <= link[:, None]  # (P, n)
    rel = rel * mask[..., None]
    G = np.stack([-rel[..., 1], rel[..., 0]], axis=-2)  # (P, 2, n): perp(X - J_a)
    v = np.einsum("pda,a->pd", G, qd)  # point velocity (P, 2)
    diff = points[:, None, :] - centers[None, :, :]  # (P, k, 2)
    d = np.sqrt(np.einsum("pkd,pkd->pk", diff, diff))
    nrm = diff / np.maximum(d, 1e-300)[..., None]
    grad = np.einsum("pda,pkd->pka", G, nrm)
    vn = np.einsum("pd,pkd->pk", v, nrm)
    vperp = v[:, None, :] - vn[..., None] * nrm  # (P, k, 2)
    first = np.einsum("pda,pkd->pka", G, vperp) / np.maximum(d, 1e-300)[..., None]
    r = np.einsum("pad,pkd->pka", rel, nrm)  # n . (X - J_a), zero for a > i
    # sum_b qd_b r_max(a, b) = r_a sum_{b <= a} qd_b + sum_{b > a} qd_b r_b
    qm = qd * mask  # joints that move the point
    low = r * np.cumsum(qm, axis=1)[:, None, :]
    tail = np.cumsum((qm[:, None, :] * r)[..., ::-1], axis=-1)[..., ::-1]
    high = np.concatenate([tail[..., 1:], np.zeros_like(tail[..., :1])], axis=-1)
    hess_qd = first - (low + high) * mask[:, None, :]
    return d, grad, hess_qd, np.hypot(v[:, 0], v[:, 1]), G
