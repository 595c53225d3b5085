"""The radial certificate of ArmReach's end-effector barriers: the push-speed table and its tests.

Why each barrier row can be met (see :class:`~safe_envs.arm_reach.env.ArmReachEnv`,
"Certified Region", conditions 4 and 5): the slowest push of the end effector
``v(r, beta)`` over all poses at radius ``r`` (:func:`push_speed_table`), the
radial test of each obstacle on a polar grid around its centre
(:func:`radial_ratios`), the gap two inflated disks need (:func:`crevice_gap`) and
the largest ``max_joint_speed * dt`` each passes at (:func:`radial_step_limits`,
:func:`crevice_step_limit`). Free functions of the link lengths, ``Lambda_1,
Lambda_2`` (``lams``), ``sigma = max_joint_speed * dt`` and ``rho =
joint_speed_noise / max_joint_speed``.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from safe_envs.arm_reach.params import CREVICE_SAFETY, MAX_STEP_ANGLE, RADIAL_SAFETY
from safe_envs.arms.kinematics import _angles
from safe_envs.spec import Array

__all__ = [
    "crevice_gap",
    "crevice_step_limit",
    "push_speed_table",
    "radial_ratios",
    "radial_step_limits",
]

# The push-speed table v(r, beta) of the radial certificate.
_PUSH_R_BINS = 256  # end-effector radius bins over [0, reach]
_PUSH_BETA_NODES = 33  # directions beta over [0, pi/2] (v is even and pi-periodic in beta)
_PUSH_POSE_GRID = 257  # relative-angle grid per joint (2 links: 8x finer, it is 1-D)
_CERT_PSI = np.linspace(0.0, math.pi, 121)[:, None]  # direction from the centre (mirror: half)
_CERT_DEPTH = np.linspace(0.0, 1.0, 24)[None, :] ** 2  # from the disk out to where h pays alone


@functools.lru_cache(maxsize=256)
def push_speed_table(lengths: tuple[float, ...]) -> Array:
    """``v(r, beta)``: the slowest push of the end effector, over every pose at radius ``r``.

    For a pose ``q`` with ``|p(q)| = r`` and the unit direction ``n`` at angle ``beta``
    from ``p``, the fastest the joints (``|qdot_i| <= 1``) move the end effector along
    ``n`` is ``||J(q)^T n||_1``; ``v(r, beta)`` is its minimum over all such poses (the
    first joint only rotates the picture, so poses are the relative angles ``q_2..q_n``
    on a grid). Rows: ``_PUSH_R_BINS`` radius bins of ``[0, reach]``; columns:
    ``_PUSH_BETA_NODES`` directions over ``[0, pi/2]`` (``v`` is even and ``pi``-periodic
    in ``beta``). Each entry is the minimum over its bin and both neighbouring bins and
    directions (a margin for the grids); ``inf`` where no pose reaches. Computed once per
    link-length tuple (about 0.15 s for 3 links).
    """
    a = np.asarray(lengths, dtype=np.float64)
    n, reach = a.shape[0], float(a.sum())
    if n == 2:
        q = np.zeros((8 * _PUSH_POSE_GRID, 2))
        q[:, 1] = np.linspace(-math.pi, math.pi, 8 * _PUSH_POSE_GRID)
    else:
        grid = np.linspace(-math.pi, math.pi, _PUSH_POSE_GRID)
        axes = np.meshgrid(*([grid] * (n - 1)), indexing="ij")
        q = np.column_stack([np.zeros(axes[0].size)] + [g.ravel() for g in axes])
    c, s = _angles(q)
    ac, as_ = c * a, s * a
    px, py = ac.sum(-1), as_.sum(-1)
    r = np.hypot(px, py)
    jx = -np.cumsum(as_[:, ::-1], -1)[:, ::-1]
    jy = np.cumsum(ac[:, ::-1], -1)[:, ::-1]
    ux, uy = px / np.maximum(r, 1e-300), py / np.maximum(r, 1e-300)
    radial, tangential = ux[:, None] * jx + uy[:, None] * jy, -uy[:, None] * jx + ux[:, None] * jy
    betas = np.linspace(0.0, math.pi / 2, _PUSH_BETA_NODES)
    push = np.zeros((r.shape[0], _PUSH_BETA_NODES))
    for k in range(n):
        push += np.abs(
            np.outer(radial[:, k], np.cos(betas)) + np.outer(tangential[:, k], np.sin(betas))
        )
    bins = np.minimum((r / reach * _PUSH_R_BINS).astype(np.int64), _PUSH_R_BINS - 1)
    order = np.argsort(bins, kind="stable")
    sorted_bins = bins[order]
    starts = np.flatnonzero(np.r_[True, sorted_bins[1:] != sorted_bins[:-1]])
    table = np.full((_PUSH_R_BINS, _PUSH_BETA_NODES), np.inf)
    table[sorted_bins[starts]] = np.minimum.reduceat(push[order], starts, axis=0)
    wide = table.copy()
    wide[1:] = np.minimum(wide[1:], table[:-1])
    wide[:-1] = np.minimum(wide[:-1], table[1:])
    out = wide.copy()
    out[:, 1:] = np.minimum(out[:, 1:], wide[:, :-1])
    out[:, :-1] = np.minimum(out[:, :-1], wide[:, 1:])
    out.setflags(write=False)
    return out


def _margin_terms(sigma: Any, rho: float, lam1: float, lam2: float) -> tuple[Any, Any]:
    """``m(d) = m0 + m1 d``: the sampled-data margin ``M dt^2 / 2`` at distance ``d``."""
    m0 = sigma**2 * (rho**2 * lam1**2 + (1 + rho) ** 3 * sigma * lam1 * lam2)
    m1 = sigma**2 * (1 + rho) ** 2 * lam2
    return m0, m1


def _polar_push(
    table: Array,
    reach: float,
    cd: Array,
    rs: Array,
    m0: Any,
    m1: Any,
    psi: Array,
    depth: Array,
) -> tuple[Array, Array, Array]:
    """The radial certificate's polar grid around each centre and the slowest push there.

    Distances ``d`` from ``R`` out to where ``(d^2 - R^2) / 2 >= 2 m(d)`` alone (scaled by
    ``depth``), directions ``psi``; returns ``d``, the end-effector radius ``|p|`` and
    ``v(|p|, beta)`` from the push table (``inf`` beyond the reach).
    """
    far = 2.0 * m1 + np.sqrt(4.0 * m1 * m1 + rs * rs + 4.0 * m0)
    d = rs + (np.maximum(far, rs) - rs) * depth
    cpsi, spsi = np.cos(psi), np.sin(psi)
    px, py = cd + d * cpsi, d * spsi
    r = np.hypot(px, py)
    cos_beta = np.abs(px * cpsi + py * spsi) / np.maximum(r, 1e-300)
    beta = np.arccos(np.minimum(cos_beta, 1.0))
    i = np.minimum((r / reach * _PUSH_R_BINS).astype(np.int64), _PUSH_R_BINS - 1)
    j = np.rint(beta * ((_PUSH_BETA_NODES - 1) / (math.pi / 2))).astype(np.int64)
    push = np.where(r <= reach * (1 + 1e-12), table[i, j], np.inf)
    return d, r, push


def radial_ratios(
    table: Array,
    reach: float,
    lams: tuple[float, float],
    sigma: float,
    rho: float,
    centre_dist: Array,
    safe_radius: Array,
) -> tuple[Array, Array]:
    """The radial certificate of each obstacle: its worst ratio and the radius where it occurs.

    At an end-effector position ``p`` at distance ``d >= R`` from the centre (``R`` the
    inflated radius) the barrier's own row, times ``dt``, reads ``2 sigma (1 - rho) d
    ||J^T n||_1 + (d^2 - R^2) / 2 >= m(d)``. Its worst case over the poses reaching ``p``
    replaces ``||J^T n||_1`` by ``v(|p|, beta)``; the ratio of the two sides is evaluated
    on a polar grid around the centre (``_CERT_PSI`` x ``_CERT_DEPTH``, out to the
    distance where ``(d^2 - R^2) / 2 >= 2 m(d)`` alone) and minimised (``inf``: the arm
    never reaches near the obstacle).
    """
    lam1, lam2 = lams
    m0, m1 = _margin_terms(sigma, rho, lam1, lam2)
    cd = np.asarray(centre_dist, dtype=np.float64)[:, None, None]
    rs = np.asarray(safe_radius, dtype=np.float64)[:, None, None]
    d, r, push = _polar_push(table, reach, cd, rs, m0, m1, _CERT_PSI, _CERT_DEPTH)
    lhs = 2.0 * sigma * (1.0 - rho) * d * push + 0.5 * (d * d - rs * rs)
    ratio = (lhs / (m0 + m1 * d)).reshape(cd.shape[0], -1)
    worst = np.argmin(ratio, axis=1)
    k = np.arange(cd.shape[0])
    return ratio[k, worst], r.reshape(cd.shape[0], -1)[k, worst]


def crevice_gap(sigma: Any, rho: float, lams: tuple[float, float], safe_radius: Any) -> Any:
    """The certified gap between two inflated disks, the smaller of radius ``R``.

    Between two disks the rows push opposite ways; the combination of the two that
    cancels the action (the crevice point on the segment between the centres) leaves
    only ``h / (2 dt)`` to pay for the margin and the noise, which needs a gap of
    ``4 rho sigma Lambda_1 + 2 m(R) / R``; certified: ``CREVICE_SAFETY`` times that.
    """
    lam1, lam2 = lams
    m0, m1 = _margin_terms(sigma, rho, lam1, lam2)
    rs = np.asarray(safe_radius, dtype=np.float64)
    return CREVICE_SAFETY * (4.0 * rho * sigma * lam1 + 2.0 * (m0 + m1 * rs) / rs)


def radial_step_limits(
    table: Array,
    reach: float,
    lams: tuple[float, float],
    rho: float,
    centre_dist: Array,
    safe_radius: Array,
    coarse: bool = False,
) -> Array:
    """Per obstacle, the largest ``max_joint_speed * dt`` (``<= MAX_STEP_ANGLE``) it passes at.

    At each point of the certificate's grid the condition ``2 sigma (1 - rho) d v + h / 2
    >= RADIAL_SAFETY m(d)`` is ``g(sigma) <= 0`` for a convex cubic ``g`` with ``g(0) <= 0``;
    Newton's method from the right finds its positive root. The grid depends on ``sigma``
    (how far out it reaches), so it is built twice: at ``MAX_STEP_ANGLE``, then at the limit
    found. It places the certified edges and words the reasons; the test that decides is
    ``radial_ratios`` (the two agree to about 1%). ``coarse``: every 4th direction and
    every 3rd distance only, a quick upper bound to rank many layouts by.
    """
    psi, depth = (_CERT_PSI[::4], _CERT_DEPTH[:, ::3]) if coarse else (_CERT_PSI, _CERT_DEPTH)
    lam1, lam2 = lams
    cd = np.asarray(centre_dist, dtype=np.float64)[:, None, None]
    rs = np.asarray(safe_radius, dtype=np.float64)[:, None, None]
    limit = np.full(cd.shape, MAX_STEP_ANGLE)
    big_b = (1 + rho) ** 3 * lam1 * lam2
    for _ in range(2):
        m0 = (rho * lam1) ** 2 * limit**2 + big_b * limit**3
        m1 = (1 + rho) ** 2 * lam2 * limit**2
        d, _, push = _polar_push(table, reach, cd, rs, m0, m1, psi, depth)
        big_a = RADIAL_SAFETY * ((rho * lam1) ** 2 + (1 + rho) ** 2 * lam2 * d)
        b = RADIAL_SAFETY * big_b
        c = 2.0 * (1.0 - rho) * d * np.where(np.isfinite(push), push, 0.0)
        half_h = 0.5 * (d * d - rs * rs)
        # start at the root without the cubic term (above the true root), then Newton
        x = np.minimum((c + np.sqrt(c * c + 2.0 * big_a * half_h)) / (2.0 * big_a), 1.0)
        for _ in range(8):
            g = (big_a + b * x) * x * x - c * x - half_h
            slope = (2.0 * big_a + 3.0 * b * x) * x - c
            x = np.where(g > 0, x - g / np.maximum(slope, 1e-300), x)
        root = np.where(np.isfinite(push), x, np.inf)
        limit = np.minimum(root.reshape(cd.shape[0], -1).min(axis=1), MAX_STEP_ANGLE)[:, None, None]
    return limit[:, 0, 0]


def crevice_step_limit(
    rho: float, lams: tuple[float, float], gap: Array, safe_radius: Array
) -> Array:
    """Per pair, the largest ``max_joint_speed * dt`` whose crevice gap fits (0: none)."""
    gap = np.asarray(gap, dtype=np.float64)
    low, high = np.zeros_like(gap), np.full_like(gap, MAX_STEP_ANGLE)
    ok_high = gap >= crevice_gap(MAX_STEP_ANGLE, rho, lams, safe_radius)
    for _ in range(40):
        mid = 0.5 * (low + high)
        fits = gap >= crevice_gap(mid, rho, lams, safe_radius)
        low, high = np.where(fits, mid, low), np.where(fits, high, mid)
    return np.where(ok_high, MAX_STEP_ANGLE, low)
