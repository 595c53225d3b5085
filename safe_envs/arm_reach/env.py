"""ArmReach: a planar serial arm reaching a target while its end effector avoids obstacles.

The chapter's Example 9.1, Practice Problems 3-6 and the 3-link simulation of
Figure 9.8, as a Gymnasium environment with its control-affine model and
certified barrier functions (:class:`~safe_envs.spec.SafetySpec`), and what
the env declares to the generic tooling (:class:`~safe_envs.interface.SafeEnv`):
its nominal controllers (:class:`ArmReachReaching`, Problem 3's
:class:`ArmReachInverseKinematics`), its HJ reachability problems (the
obstacle BRT and the reach-avoid tube, :func:`arm_problem`, with the layouts
whose tables ship, :data:`SHIPPED_ARM_LAYOUTS`) and its report figure (the
end-effector paths over the workspace).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numba
import numpy as np
from gymnasium import spaces

from safe_envs.arm_reach.nominal import ArmReachReaching
from safe_envs.arm_reach.params import (
    CERTIFIED_N_LINKS,
    COLLISION_MODES,
    CREVICE_SAFETY,
    ENV_ID,
    LINKS_UNCERTIFIED,
    MAX_ABS_ANGLE,
    MAX_NOISE_RATIO,
    MAX_OBSTACLE_EXTENT,
    MAX_POINTS_PER_LINK,
    MAX_STEP_ANGLE,
    NOISE_MODES,
    RADIAL_SAFETY,
    SAMPLING_HITS,
    SAMPLING_TRIALS,
)
from safe_envs.arm_reach.reachability import (
    arm_reachability_problems,
    arm_shipped_tables,
    arm_value_table_refs,
)
from safe_envs.arms.kinematics import (
    _angles,
    cover_points,
    forward_kinematics,
    jacobian,
    joint_positions,
    segment_clearances,
)
from safe_envs.errors import (
    ConfigurationError,
    check_bool,
    check_certified,
    check_choice,
    check_finite,
    check_range,
    check_reset_options,
)
from safe_envs.interface import Figure, SafeEnv, WorkspaceFigure
from safe_envs.reachability import ReachabilityProblem
from safe_envs.spec import Array, Barrier, BarrierTerms, Disturbance, Lyapunov, SafetySpec

__all__ = ["ArmReachEnv"]

# The push-speed table v(r, beta) of the radial certificate.
_PUSH_R_BINS = 256  # end-effector radius bins over [0, reach]
_PUSH_BETA_NODES = 33  # directions beta over [0, pi/2] (v is even and pi-periodic in beta)
_PUSH_POSE_GRID = 257  # relative-angle grid per joint (2 links: 8x finer, it is 1-D)
_CERT_PSI = np.linspace(0.0, math.pi, 121)[:, None]  # direction from the centre (mirror: half)
_CERT_DEPTH = np.linspace(0.0, 1.0, 24)[None, :] ** 2  # from the disk out to where h pays alone


@functools.lru_cache(maxsize=256)
def _push_speed_table(lengths: tuple[float, ...]) -> Array:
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


def _radial_ratios(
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


def _crevice_gap(sigma: Any, rho: float, lams: tuple[float, float], safe_radius: Any) -> Any:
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


def _radial_step_limits(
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
    ``_radial_ratios`` (the two agree to about 1%). ``coarse``: every 4th direction and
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


def _crevice_step_limit(
    rho: float, lams: tuple[float, float], gap: Array, safe_radius: Array
) -> Array:
    """Per pair, the largest ``max_joint_speed * dt`` whose crevice gap fits (0: none)."""
    gap = np.asarray(gap, dtype=np.float64)
    low, high = np.zeros_like(gap), np.full_like(gap, MAX_STEP_ANGLE)
    ok_high = gap >= _crevice_gap(MAX_STEP_ANGLE, rho, lams, safe_radius)
    for _ in range(40):
        mid = 0.5 * (low + high)
        fits = gap >= _crevice_gap(mid, rho, lams, safe_radius)
        low, high = np.where(fits, mid, low), np.where(fits, high, mid)
    return np.where(ok_high, MAX_STEP_ANGLE, low)


_EDGES: list[dict[str, Any]] | None = None  # ArmReachEnv.certified_edges, computed once


@numba.njit(cache=True, nogil=True)
def _end_effector_terms_kernel(
    q: Array, lengths: Array, obstacles: Array, consts: Array, out: Array
) -> None:
    """Every term of the end-effector barrier rows at ``q`` in one compiled pass.

    The operations of :meth:`ArmReachEnv._fused_terms_python` in the same order (the
    filter's hot path; tested equal to it and to the generic per-row composition):
    ``h_j = ||p - c_j||^2 - (r_j + delta)^2`` (eq. 68), ``L_g h_j = max_joint_speed
    grad h_j`` with ``grad h_j = 2 J^T (p - c_j)``, the worst case ``-eps ||grad h_j||_1``
    of the box-bounded joint-speed noise and the sampled-data rate bound of
    :meth:`ArmReachEnv._rate_bound`.

    Args:
        q: the joint angles, shape ``(n,)``.
        lengths: the link lengths, shape ``(n,)``.
        obstacles: ``(c_x, c_y, (r + delta)^2)`` per obstacle, shape ``(k, 3)``.
        consts: ``(max_joint_speed, eps, 2 eps^2 L1^2, 2 w^2 L2, dt w L1)``.
        out: filled with the values (``k``), the drift terms ``L_f h`` (``k`` zeros:
            the arm has no drift), ``L_g h`` (``k n``, row major), the worst cases
            (``k``) and the rate bounds (``k``), shape ``(k (n + 4),)``: the layout of
            ``SafetySpec.fused_terms_flat``. (Written in place: returning a new array
            from compiled code costs more than this whole pass.)
    """
    n = q.shape[0]
    k = obstacles.shape[0]
    speed, eps = consts[0], consts[1]
    base_rate, rate_gain, rate_reach = consts[2], consts[3], consts[4]
    cs = np.empty(n)
    ss = np.empty(n)
    theta = px = py = 0.0
    for i in range(n):
        theta += q[i]
        c = math.cos(theta) * lengths[i]
        s = math.sin(theta) * lengths[i]
        cs[i], ss[i] = c, s
        px += c
        py += s
    jx = np.empty(n)  # Jacobian columns, from the last link inward (reverse cumulative sums)
    jy = np.empty(n)
    acc_x = acc_y = 0.0
    for i in range(n - 1, -1, -1):
        acc_x -= ss[i]
        acc_y += cs[i]
        jx[i], jy[i] = acc_x, acc_y
    for j in range(k):
        dx, dy = px - obstacles[j, 0], py - obstacles[j, 1]
        d2 = dx * dx + dy * dy
        two_dx, two_dy = 2.0 * dx, 2.0 * dy
        total = 0.0
        for i in range(n):
            g = two_dx * jx[i] + two_dy * jy[i]
            out[2 * k + j * n + i] = speed * g
            total += abs(g)
        out[j] = d2 - obstacles[j, 2]
        out[k + j] = 0.0
        out[k * (n + 2) + j] = -eps * total if eps != 0.0 else 0.0
        out[k * (n + 3) + j] = base_rate + rate_gain * (math.sqrt(d2) + rate_reach)


class ArmReachEnv(SafeEnv):
    r"""A planar ``n``-link arm reaches a target while its end effector (or every link) keeps clear.

    ## Description
    The chapter's Example 9.1 and Practice Problems 3-6 (Figure 9.7) and its
    3-link simulation (Figure 9.8). The arm is velocity controlled (eq. 60):
    the action sets the joint velocities ``qdot = max_joint_speed * u``, held
    for ``dt`` (zero-order hold, integrated exactly). With the default
    ``collision="end_effector"`` only the end effector must avoid the obstacles;
    the links may cross them (Problem 4). With ``collision="links"`` every link
    segment must keep its clearance from every obstacle (whole-arm collision,
    issue 12; outside the certified region, see below). By default each episode
    places one obstacle on the straight end-effector path from the start pose to
    the target, so a greedy controller collides (Figure 9.8).

    ## Action Space
    ``Box(-1, 1, (n_links,), float32)``, normalized joint velocities.

    | Num | Action                          | Min | Max | Unit                   |
    |-----|---------------------------------|-----|-----|------------------------|
    | i   | velocity of joint i (i < n)     | -1  | 1   | ``max_joint_speed`` rad/s |

    An action outside the box is clipped (``info["action_clipped"] = True``); a
    non-finite action raises ``ValueError`` and leaves the state unchanged.

    ## Observation Space
    ``Box(-inf, inf, (2 n + 4 + 4 k,), float32)`` for ``n`` links and ``k`` obstacles:

    | Index             | Observation                                           | Unit |
    |-------------------|-------------------------------------------------------|------|
    | 0 .. n-1          | ``cos(q_i)``, relative joint angles                    | -    |
    | n .. 2n-1         | ``sin(q_i)``                                          | -    |
    | 2n, 2n+1          | target ``(x, y)``                                     | m    |
    | 2n+2, 2n+3        | end effector minus target ``p - p_target``             | m    |
    | 2n+4+4j .. +1     | obstacle ``j`` centre minus end effector ``c_j - p``   | m    |
    | 2n+6+4j           | obstacle ``j`` radius ``r_j``                           | m    |
    | 2n+7+4j           | obstacle ``j`` clearance ``||p - c_j|| - r_j - delta`` | m    |

    With ``collision="links"`` the clearance entry ``2n+7+4j`` is the smallest
    clearance of any link to obstacle ``j``, ``min_i dist(link_i, c_j) - r_j -
    delta`` (the rest of the layout is unchanged).

    The true state (``env.unwrapped.state``) is the joint-angle vector ``q``
    (rad, wrapped to ``[-pi, pi)``), shape ``(n,)``.

    ## Rewards
    ``r_t = -||p(q_{t+1}) - p_target|| - w_ctrl ||u_t||^2``, with both terms in
    ``info`` (``reward_dist``, ``reward_ctrl``). Safety is not in the reward: it
    is the separate per-step cost ``info["cost"]`` (Safety-Gymnasium
    convention), ``1.0`` on a step whose resulting state violates any
    constraint, else ``0.0``. ``info["collision"]`` is true when the end
    effector (with ``collision="links"``: any link) is inside an obstacle disk
    itself (clearance excluded).

    ## Safety
    Constraint per obstacle ``j`` with centre ``c_j``, radius ``r_j`` and the
    clearance ``delta`` (eq. 68, joint-space form of eq. 67):
    ``h_j(q) = ||p(q) - c_j||^2 - (r_j + delta)^2 >= 0``. The same functions are
    the certified barriers (``env.unwrapped.safety``, class-K gain
    ``alpha = 0.5 / dt``), robust to the declared noise and with the safety
    filter's sampled-data margin ``M_j dt / 2`` (``M_j`` the barrier's
    ``rate_bound``); where that certificate holds is the next section. The
    backup action is zero velocity without noise, else the push-away action
    ``u = sign(J^T (p - c_j))`` for the nearest obstacle. The spec's
    ``state_box`` is ``[-pi, pi]^n`` (all joint angles).

    **Whole-arm collision** (``collision="links"``). The constraints are the
    exact segment-to-disk clearances ``c_ij(q) = dist(link_i(q), c_j) - (r_j +
    delta) >= 0`` per link ``i`` and obstacle ``j`` (in m,
    :func:`safe_envs.arms.kinematics.segment_clearances`; ``info["constraint_values"]``
    lists them link by link). The segment distance is only once differentiable,
    so the barriers live on a *cover*: each link carries ``points_per_link``
    points ``X_p`` at fractions ``t = 1/m, .., 1`` of its length
    (:func:`safe_envs.arms.kinematics.cover_points`), and per point and obstacle

        h_pj(q) = ||X_p(q) - c_j||^2 - (R_j^2 + s_i^2),   R_j = r_j + delta,

    with ``s_i = a_i / (2 m)`` half the spacing of the points on link ``i``
    (gradient ``2 (X_p - c_j) . perp(X_p - J_k)`` for the joints ``k`` that
    move the point, zero beyond). A chord of length ``2 s`` whose ends lie
    outside the circle of radius ``sqrt(R^2 + s^2)`` cannot enter the circle of
    radius ``R``, so every ``h_pj >= 0`` keeps every link clear; the base
    closes the first chord of link 0, so the layout keeps the base beyond
    ``sqrt(R_j^2 + s_0^2)`` (given obstacles that do not are refused).
    The dynamics are those of the end effector (relative degree one,
    ``qdot = max_joint_speed u + w``), so these are zeroing barriers with the
    same gain, robustness and sampled-data margin; their ``rate_bound`` is the
    end-effector bound with the point's own lever constants: ``M = 2 eps^2
    Lambda_1p^2 + 2 w^2 Lambda_2p (|X_p - c_j| + dt w Lambda_1p)`` with
    ``w = max_joint_speed + eps``, ``l_pk = a_k + .. + a_{i-1} + t a_i`` (a bound
    on ``|X_p - J_k|``), ``Lambda_1p = sum_k l_pk`` and ``Lambda_2p = sum_k
    (2 k + 1) l_pk`` (0-based ``k``; derivation in ``_link_rate_bounds``). The
    backup and the adversarial noise read these barriers (the nearest cover
    point). HJ value tables model the end-effector constraint only: a
    ``"links"`` spec declares none.

    ## Certified Region
    A configuration is accepted when every argument lies in its range (the
    Arguments table; otherwise ``ConfigurationError``) and it is certified
    (otherwise ``UncertifiedConfigurationError``, naming each violated condition,
    its parameters and the certified limit, unless ``allow_uncertified=True``: the
    spec's ``uncertified`` then says why, and every shield reports it). Certified
    means: at every state with all ``h_j >= 0`` one action in ``[-1, 1]^n`` meets
    every row of the filter jointly,
    ``L_g h_j u + min_w grad h_j . E w >= -min(alpha h_j, h_j / dt) + M_j dt / 2``.
    Write ``sigma = max_joint_speed * dt`` (joint angle per step), ``rho =
    joint_speed_noise / max_joint_speed``, ``R_j = r_j + delta``,
    ``Lambda_1 = sum_i i a_i``, ``Lambda_2 = sum_i i^2 a_i`` and
    ``m(d) = sigma^2 (rho^2 Lambda_1^2 + (1 + rho)^2 Lambda_2 (d + (1 + rho) sigma
    Lambda_1))`` (``= M_j dt^2 / 2`` at distance ``d = ||p - c_j||``). The region:

    1. ``n_links`` is 2 or 3;
    2. ``rho <= 0.2``;
    3. ``sigma <= 0.1`` rad;
    4. every obstacle passes the *radial test*: at every end-effector position
       ``p`` at distance ``d >= R_j`` from ``c_j``,
       ``2 sigma (1 - rho) d v(|p|, beta) + (d^2 - R_j^2) / 2 >= 1.1 m(d)``;
    5. every two inflated disks are at least
       ``G = 2 (4 rho sigma Lambda_1 + 2 m(R) / R)`` apart (``R`` the smaller
       ``R_j``; overlapping disks are not certified);
    6. sampled layouts (no ``obstacles=``): of 300 draws of the sampler from a
       fixed seed, at least 3 meet 4 and 5 (so every reset finds certified
       layouts quickly); every sampled layout then meets them (the sampler rejects
       the rest).

    Conditions 4 and 5 are checked for every layout: at construction, and for
    ``obstacles`` given through ``reset(options=...)``. ``v(r, beta)`` is the
    arm's slowest push: the minimum, over all poses with the end effector at
    radius ``r``, of ``||J^T n||_1`` for the unit direction ``n`` at angle
    ``beta`` from ``p`` (``beta`` the angle between ``p`` and ``p - c_j``); it
    is tabulated per link lengths (256 radius bins by 33 directions, each the
    minimum over a 257-point grid per relative joint angle and over neighbouring
    cells) and is zero at the *singular radii* ``|a_1 +- a_2 +- ..|`` of
    straightened or folded arms. Test 4 runs on a polar grid of 121 directions
    by 24 distances around each centre.

    Why: for one barrier the row, times ``dt``, is ``2 sigma (1 - rho) d
    ||J^T n||_1 + h_j / 2 >= m(d)`` at its best action ``u = sign(J^T n)``
    (``min(alpha h, h / dt) = h / (2 dt)``), and 4 is that inequality at the
    worst pose, with the margin raised by 10%. It fails where the arm cannot push
    the end effector away (``v = 0``: the disk's nearest or farthest radius
    ``||c_j| -+ R_j|`` near a singular radius) or where the disk is too small for
    the step (``m`` has terms free of ``d``). Between two disks the two rows push
    opposite ways: at the crevice point the combination of the rows that cancels
    the action leaves only ``h / 2`` to pay ``m`` and the noise
    (``2 rho sigma d Lambda_1``), which needs the gap ``4 rho sigma Lambda_1 + 2
    m(R) / R``; 5 asks for twice that. 4 and 5 make each barrier feasible alone
    and keep two rows from both binding in a crevice; the joint claim was
    verified by dense sampling (the exact joint linear program on states
    sampled uniformly, on each inflated circle through inverse kinematics, in the
    crevices and near singular poses, then refined around the worst; about 90
    million states): no infeasible certified state in 3,330 layouts (the
    certified edges, 160 random draws of the region, and 1,640 fixed layouts at
    its very edge, ``sigma`` at 0.99 of the layout's limit, 300 of them limited
    by 5). With the margin ``M_j`` raised by 10% 19 of those layouts, all at or
    next to the edge, had some infeasible state; the smallest factor that kept
    every state feasible was 1.07.

    Read plainly: the default arm is certified up to ``sigma`` of about 0.05 rad
    (twice the default ``0.025``), and about 0.03 rad with ``rho = 0.2``; 2-link
    arms up to 0.1 rad. ``n_obstacles=3`` with ``rho = 0.2`` on the default arm
    is not certified at the default speed (its sampled layouts rarely pass).
    ``ArmReachEnv.sample_certified_kwargs(rng)`` draws configurations across the
    region and ``ArmReachEnv.certified_edges()`` lists its edges and corners (for
    generic tools such as ``python -m wrappers.certify``).

    **``collision="links"`` is not certified** (always refused without
    ``allow_uncertified=True``; the reason is the spec's ``uncertified``).
    Each link barrier is sound where the filter's rows are met (``h_pj`` then
    stays non-negative at every instant of the held plant, and the cover keeps
    the links clear), but no condition is derived under which every row can be
    met at once, and the plain analogue of the radial test fails: a cover point
    of link ``i`` (0-based) is the end effector of the sub-arm ``a_0, ..,
    a_{i-1}, t a_i``, whose push ``||G_p^T n||_1`` vanishes where its circle
    about the joints is tangent to the inflated disk (for link 0, the point on
    the line from the base through ``c_j``: ``L_g h = 0`` at ``h = 0``, so the
    sampled-data row ``0 >= M dt / 2`` has no solution;
    ``tests/arm_reach/test_arm_collision.py`` builds that state); these *sub-arm singular
    radii* ``|a_0 +- .. +- t a_i|`` fill the workspace. Several cover points of
    one obstacle also bind together (a link sliding along a disk, a disk in the
    crook between two links), which a per-obstacle crevice gap does not cover.
    The joint linear program sampled on sampled layouts (states in the
    barriers' set, refined toward the smallest margin) found no infeasible state
    on the default arm without noise (8 layouts, also 8 with 3 obstacles), but
    infeasible ones in 1 of 8 layouts with ``joint_speed_noise=0.1`` and in 2
    of 6 two-link layouts with 2 obstacles, ``max_joint_speed=1`` and
    ``joint_speed_noise=0.1``. Where the rows are infeasible the shield (with
    the default ``relax="backup"``) applies the backup: zero joint velocity
    without noise, which keeps the pose, so without noise the shielded arm never
    violates (the rows hold, or it stands still); with noise the backup pushes
    the nearest cover point away and no guarantee is claimed.

    ## Starting State
    ``q_0 = initial_joint_angles + U(-reset_noise_scale, reset_noise_scale)``.
    The target is sampled reachable (``0.3 L <= ||p_target|| <= 0.9 L`` for the
    reach ``L = sum a_i``) and at least ``0.4 L`` from the start; the obstacle
    centre lies on the segment from the start end-effector position to the
    target, with radius ``U(0.05 L, 0.1 L)``, keeping the start and the target
    clear by ``0.1 L`` beyond the clearance, the obstacle inside the workspace,
    its inflated disk away from the radii of straightened or folded arm
    configurations (where ``J^T (p - c) = 0``) and, for a certified
    configuration, the layout certified (conditions 4 and 5 above); further
    obstacles (``n_obstacles > 1``) are placed uniformly in the workspace under
    the same rules. Given ``target=`` or ``obstacles=`` (at construction or
    through ``reset(options=...)``, a dict) fix the layout instead; ``options``
    may also give ``joint_angles`` (each within ``+-1e3`` rad). Obstacle
    coordinates and radii must lie within ``1e3`` reaches.

    With ``collision="links"`` sampled layouts also keep the base and every
    cover point of the start pose ``0.05 L`` beyond their cover radius
    ``sqrt(R_j^2 + s_i^2)`` (so the start lies in the barriers' set, every link
    clear); the first obstacle still lies on the straight end-effector path,
    and the target's reaching pose need not be link-clear. Given obstacles must
    keep the base beyond ``sqrt(R_j^2 + s_0^2)`` and the start pose's cover
    points beyond their cover radius plus the reach of the start-pose noise
    (``ConfigurationError`` otherwise).

    ## Episode End
    Truncation by the time limit (``max_episode_steps=200``, 10 s at the
    default ``dt``). Termination only on a violation, and only with
    ``terminate_on_violation=True``. ``info["is_success"]`` is true when the end
    effector is within ``success_tolerance`` of the target.

    ## Arguments
    ``gym.make("safe_envs/ArmReach-v0", n_links=2, clearance=0.1)``

    | Parameter | Type | Default | Description |
    |---|---|---|---|
    | ``n_links`` | int | ``3`` | number of links (>= 2; certified: 2 or 3) |
    | ``link_lengths`` | tuple or None | ``None`` | lengths ``a_i`` in m; ``None`` means 1.0 each |
    | ``obstacles`` | list or None | ``None`` | fixed ``[(x, y, r), ...]``; ``None`` samples |
    | ``n_obstacles`` | int | ``1`` | number of sampled obstacles |
    | ``target`` | tuple or None | ``None`` | fixed target ``(x, y)``; ``None`` samples |
    | ``clearance`` | float | ``0.05`` | ``delta`` of eq. 68, m |
    | ``max_joint_speed`` | float | ``0.5`` | joint speed at `` | u_i | = 1``, rad/s |
    | ``joint_speed_noise`` | float | ``0.0`` | noise bound, rad/s (certified: ``<= 0.2`` speed) |
    | ``noise_mode`` | str | ``"uniform"`` | ``uniform``, ``extreme`` or ``adversarial`` (*) |
    | ``dt`` | float | ``0.05`` | control period, s, in ``(0, 1]`` |
    | ``ctrl_cost_weight`` | float | ``0.05`` | ``w_ctrl`` |
    | ``success_tolerance`` | float | ``0.1`` | success radius, m |
    | ``initial_joint_angles`` | tuple or None | ``None`` | ``None``: ``(0, pi/(2(n-1)), ...)`` |
    | ``reset_noise_scale`` | float | ``0.1`` | start-pose noise, rad |
    | ``terminate_on_violation`` | bool | ``False`` | end the episode on a violating step |
    | ``collision`` | str | ``"end_effector"`` | ``"end_effector"`` or ``"links"`` (uncertified) |
    | ``points_per_link`` | int | ``4`` | cover points per link with ``"links"``, 1-32 |
    | ``allow_uncertified`` | bool | ``False`` | run outside the certified region (warns) |
    | ``render_mode`` | str or None | ``None`` | ``"human"`` or ``"rgb_array"`` |

    (*) ``uniform``: ``w ~ U(-eps, eps)`` per joint and step; ``extreme``: ``+-eps``
    with random signs; ``adversarial``: ``+-eps`` pushing the end effector toward
    the obstacle with the least clearance (with ``collision="links"``: the cover
    point with the smallest barrier; the worst case the shields assume).

    ## Version History
    * v0: initial version. With the certified region (issue 11) the default
      configuration samples the same layouts for the same seeds as before; with
      joint-speed noise or several obstacles the sampler now skips uncertified
      draws, so some seeds give other layouts. ``collision`` and
      ``points_per_link`` (issue 12) leave the default ``"end_effector"``
      behaviour unchanged.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}
    env_id: ClassVar[str] = ENV_ID
    default_reachability_problem: ClassVar[str] = "arm_obstacle_brt"

    def __init__(
        self,
        n_links: int = 3,
        link_lengths: Sequence[float] | None = None,
        obstacles: Sequence[Sequence[float]] | None = None,
        n_obstacles: int = 1,
        target: Sequence[float] | None = None,
        clearance: float = 0.05,
        max_joint_speed: float = 0.5,
        joint_speed_noise: float = 0.0,
        noise_mode: str = "uniform",
        dt: float = 0.05,
        ctrl_cost_weight: float = 0.05,
        success_tolerance: float = 0.1,
        initial_joint_angles: Sequence[float] | None = None,
        reset_noise_scale: float = 0.1,
        terminate_on_violation: bool = False,
        collision: str = "end_effector",
        points_per_link: int = 4,
        allow_uncertified: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(n_links, bool) or not isinstance(n_links, (int, np.integer)) or n_links < 2:
            raise ConfigurationError(f"n_links={n_links!r} must be an integer >= 2")
        self.n_links = int(n_links)
        n = self.n_links
        if link_lengths is None:
            lengths = np.ones(n)
        else:
            check_finite("link_lengths", link_lengths)
            lengths = np.asarray(link_lengths, dtype=np.float64)
            if lengths.shape != (n,):
                raise ConfigurationError(
                    f"link_lengths must have {n} entries (one per link), got {list(link_lengths)}"
                )
            if np.any(lengths <= 0):
                raise ConfigurationError(
                    f"link_lengths={list(link_lengths)} must all be > 0 (allowed: (0, inf))"
                )
        self.link_lengths = tuple(float(a) for a in lengths)
        self._a = lengths
        self.reach = float(lengths.sum())
        longest = float(lengths.max())
        self.inner_radius = max(0.0, 2 * longest - self.reach)

        self.clearance = check_range("clearance", clearance, 0.0, self.reach)
        self.max_joint_speed = check_range(
            "max_joint_speed", max_joint_speed, 0.0, math.inf, low_inclusive=False
        )
        self.joint_speed_noise = check_range("joint_speed_noise", joint_speed_noise, 0.0)
        self.noise_mode = check_choice("noise_mode", noise_mode, NOISE_MODES)
        self.dt = check_range("dt", dt, 0.0, 1.0, low_inclusive=False)
        self.ctrl_cost_weight = check_range("ctrl_cost_weight", ctrl_cost_weight, 0.0)
        self.success_tolerance = check_range(
            "success_tolerance", success_tolerance, 0.0, self.reach, low_inclusive=False
        )
        self.reset_noise_scale = check_range("reset_noise_scale", reset_noise_scale, 0.0, math.pi)
        self.terminate_on_violation = check_bool("terminate_on_violation", terminate_on_violation)
        if initial_joint_angles is None:
            home = np.full(n, math.pi / (2 * (n - 1)))
            home[0] = 0.0
        else:
            home = self._check_angles("initial_joint_angles", initial_joint_angles)
        self.initial_joint_angles = tuple(float(v) for v in home)
        self._home = home

        # Constants of the sampled-data rate bound (see _rate_bound):
        # M = 2 eps^2 L1^2 + 2 w^2 L2 (|p - c| + dt w L1), w = max_joint_speed + eps
        idx = np.arange(1, n + 1)
        self._lambda1 = float(idx @ lengths)
        self._lambda2 = float((idx**2) @ lengths)
        eps, w = self.joint_speed_noise, self.max_joint_speed + self.joint_speed_noise
        self._rate_consts = (
            2.0 * eps * eps * self._lambda1**2,
            2.0 * w * w * self._lambda2,
            self.dt * w * self._lambda1,
        )
        self._kernel_consts = np.array(  # of _end_effector_terms_kernel
            [self.max_joint_speed, self.joint_speed_noise, *self._rate_consts]
        )
        # Radii of straightened/folded configurations, where J^T (p - c) can vanish.
        signs = np.array(np.meshgrid(*([[1.0, -1.0]] * (n - 1)), indexing="ij")).reshape(n - 1, -1)
        radii = np.abs(lengths[0] + lengths[1:] @ signs)
        self._singular_radii = np.unique(np.round(radii, 12))
        self._input_eye = self.max_joint_speed * np.eye(n)
        self.collision = check_choice("collision", collision, COLLISION_MODES)
        if (
            isinstance(points_per_link, bool)
            or not isinstance(points_per_link, (int, np.integer))
            or not 1 <= points_per_link <= MAX_POINTS_PER_LINK
        ):
            raise ConfigurationError(
                f"points_per_link={points_per_link!r} must be an integer in "
                f"[1, {MAX_POINTS_PER_LINK}]"
            )
        self.points_per_link = int(points_per_link)
        self._links = self.collision == "links"
        self._cover_setup()
        self.allow_uncertified = check_bool("allow_uncertified", allow_uncertified)
        self.step_angle = self.max_joint_speed * self.dt
        self.noise_ratio = self.joint_speed_noise / self.max_joint_speed
        # Parameter conditions of the certified region; the layout ones follow below.
        self._param_reasons = self._parameter_reasons()
        self._certify_layouts = not self._param_reasons

        if isinstance(n_obstacles, bool) or not isinstance(n_obstacles, (int, np.integer)):
            raise ConfigurationError(f"n_obstacles={n_obstacles!r} must be an integer in [1, 8]")
        self.n_obstacles = int(n_obstacles)
        self.target = None if target is None else tuple(self._check_target(target))
        if obstacles is None:
            check_range("n_obstacles", self.n_obstacles, 1, 8)
            self.obstacles: tuple[tuple[float, float, float], ...] | None = None
        else:
            obs_arr = self._check_obstacles(obstacles)
            self.obstacles = tuple((float(x), float(y), float(r)) for x, y, r in obs_arr)
            self.n_obstacles = len(self.obstacles)
            self._check_start_clear(obs_arr, self._home, self.reset_noise_scale)
            if self.target is not None:
                self._check_target_clear(obs_arr, np.asarray(self.target))
        # The layout conditions: a fixed layout is checked once; sampled layouts must be
        # certified, and the sampler must find certified ones (a trial with its own seed).
        if not self._certify_layouts:
            layout_reasons: list[str] = []
        elif self.obstacles is not None:
            layout_reasons = self._layout_reasons(np.asarray(self.obstacles))
        else:
            layout_reasons = self._sampling_reasons()
        self._layout_uncertified = tuple(layout_reasons)
        self._uncertified = check_certified(
            type(self).__name__, self._param_reasons + layout_reasons, self.allow_uncertified
        )
        # certify sampled layouts only where that can succeed (else the old rules alone)
        self._certify_sampled = self._certify_layouts and not (
            self.obstacles is None and layout_reasons
        )
        self._episode_uncertified: tuple[str, ...] = self._uncertified

        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode

        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        obs_dim = 2 * n + 4 + 4 * self.n_obstacles
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)

        # Episode state (set by reset).
        self._q = home.copy()
        self._target_xy = np.zeros(2)
        self._centers = np.zeros((self.n_obstacles, 2))
        self._radii = np.zeros(self.n_obstacles)
        self._safe_radii = np.zeros(self.n_obstacles)
        self._obstacle_terms: list[tuple[float, float, float]] = []
        self._obstacle_array = np.zeros((0, 3))  # the same rows, for the compiled terms
        self._safety: SafetySpec | None = None
        self._target_xy_fixed: Array | None = None
        self._trail: list[Array] = []
        self._canvas: Any = None
        # collision="links": R_j^2 + s_i^2 per cover point and obstacle, the clearances now
        self._cover_radii_sq = np.zeros((self._cover_link.shape[0], self.n_obstacles))
        self._link_cache: tuple[Array, Array] | None = None

    # ------------------------------------------------------------------ validation
    def _check_target(self, target: Sequence[float]) -> Array:
        check_finite("target", target)
        t = np.asarray(target, dtype=np.float64)
        if t.shape != (2,):
            raise ConfigurationError(f"target must be (x, y), got {target!r}")
        dist = math.hypot(t[0], t[1])
        if not (self.inner_radius <= dist <= self.reach):
            raise ConfigurationError(
                f"target={tuple(t.tolist())} is unreachable: its distance {dist:.3f} m from the "
                f"base must lie in [{self.inner_radius:.3f}, {self.reach:.3f}] m"
            )
        return t

    def _check_obstacles(self, obstacles: Sequence[Sequence[float]]) -> Array:
        check_finite("obstacles", obstacles)
        arr = np.asarray(obstacles, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
            raise ConfigurationError(
                f"obstacles must be a non-empty list of (x, y, r) triples, got {obstacles!r}"
            )
        if np.any(arr[:, 2] <= 0):
            raise ConfigurationError(
                "obstacles: every radius r must be > 0 (allowed: (0, inf)), "
                f"got {arr[:, 2].tolist()}"
            )
        limit = MAX_OBSTACLE_EXTENT * self.reach
        if np.any(np.abs(arr) > limit):
            raise ConfigurationError(
                f"obstacles: every coordinate and radius must lie in [-{limit:g}, {limit:g}] m "
                f"({MAX_OBSTACLE_EXTENT:g} reaches), got {arr.tolist()}"
            )
        return arr

    def _check_angles(self, name: str, value: Any) -> Array:
        check_finite(name, value)
        q = np.asarray(value, dtype=np.float64)
        if q.shape != (self.n_links,):
            raise ConfigurationError(
                f"{name} must have {self.n_links} entries (one per joint), got {q.tolist()}"
            )
        if np.any(np.abs(q) > MAX_ABS_ANGLE):
            raise ConfigurationError(
                f"{name}={q.tolist()} is out of range: every angle must lie in "
                f"[-{MAX_ABS_ANGLE:g}, {MAX_ABS_ANGLE:g}] rad (angles are wrapped to [-pi, pi); "
                "so far out, wrapping would keep no precision)"
            )
        return q

    def _check_start_clear(self, obstacles: Array, q0: Array, noise: float) -> None:
        p0 = forward_kinematics(q0, self._a)
        slack = self._lambda1 * noise
        for x, y, r in obstacles:
            d = float(np.hypot(p0[0] - x, p0[1] - y))
            need = r + self.clearance + slack
            if d <= need:
                raise ConfigurationError(
                    f"obstacle (x={x}, y={y}, r={r}) covers the start pose: the end effector "
                    "starts "
                    f"at {np.round(p0, 3).tolist()}, {d:.3f} m from its centre, but must be more "
                    f"than r + clearance + start-pose noise = {need:.3f} m away"
                )
        if self._links:
            self._check_links_clear(obstacles, q0, noise)

    def _check_links_clear(self, obstacles: Array, q0: Array, noise: float) -> None:
        """``collision="links"``: the base and every cover point of the start pose keep clear.

        A cover point of link ``i`` moves at most ``sum_k l_pk |dq_k|`` (its lever arms), so
        the start-pose noise ``noise`` (rad per joint) is covered by that slack.
        """
        centres, safe = obstacles[:, :2], obstacles[:, 2] + self.clearance
        base = self._base_clearance(centres, safe)
        for j in map(int, np.flatnonzero(base <= 0.0)):
            x, y, r = obstacles[j]
            raise ConfigurationError(
                f"obstacle (x={x}, y={y}, r={r}) covers the arm's base: with "
                "collision='links' the first link starts at the base, which must lie more than "
                f"sqrt((r + clearance)^2 + s^2) = {base[j] + math.hypot(*centres[j]):.3f} m "
                f"from its centre (s = {self._cover_half[0]:.3f} m, half the cover spacing on "
                f"link 0), but lies {math.hypot(*centres[j]):.3f} m away"
            )
        clear = self._cover_clearance(q0, centres, safe) - (self._cover_lam1 * noise)[:, None]
        if np.all(clear > 0.0):
            return
        p, k = (int(v) for v in np.unravel_index(int(np.argmin(clear)), clear.shape))
        x, y, r = obstacles[k]
        raise ConfigurationError(
            f"obstacle (x={x}, y={y}, r={r}) covers the start pose's link {self._cover_link[p]} "
            f"(collision='links'): its cover point at {self._cover_frac[p]:.2f} of the link "
            f"keeps {clear[p, k] + self._cover_lam1[p] * noise:.3f} m beyond its cover radius "
            "sqrt((r + clearance)^2 + s^2), and must keep more than the start-pose noise's reach "
            f"{self._cover_lam1[p] * noise:.3f} m"
        )

    def _check_target_clear(self, obstacles: Array, target: Array) -> None:
        for x, y, r in obstacles:
            d = float(np.hypot(target[0] - x, target[1] - y))
            if d <= r + self.clearance:
                raise ConfigurationError(
                    f"target {target.tolist()} lies inside obstacle (x={x}, y={y}, r={r}) inflated "
                    f"by the clearance {self.clearance}: distance {d:.3f} m <= {r + self.clearance}"
                )

    # ------------------------------------------------------------------ the certified region
    @classmethod
    def _slow_probe(cls, kwargs: dict[str, Any], rho: float, dt: float) -> ArmReachEnv:
        """The configuration at a tiny step (1e-3 rad), warnings silenced: its limits."""
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return cls(
                **kwargs,
                max_joint_speed=1e-3 / dt,
                joint_speed_noise=rho * 1e-3 / dt,
                allow_uncertified=True,
            )

    @classmethod
    def sample_certified_kwargs(cls, rng: np.random.Generator) -> dict[str, Any]:
        """``gym.make`` kwargs drawn at random across the accepted and certified region.

        ``n_links`` 2 or 3; link lengths ``None`` (1 m each) or drawn in ``[0.5, 1]`` times a
        scale in ``[0.5, 2]`` m; 1 to 3 sampled obstacles; the clearance ``0`` or up to
        ``0.05`` reach; the noise ratio ``0``, ``0.2`` (the edge) or in between, any noise
        mode; ``dt`` the default or in ``[0.01, 0.2]`` s; then ``max_joint_speed * dt``
        up to the largest value the construction trial certifies for these parameters (at
        ``0.97`` of it a quarter of the time). The result constructs without
        ``allow_uncertified`` (checked), so every reset samples certified layouts.
        """
        while True:
            n = int(rng.choice(CERTIFIED_N_LINKS))
            kwargs: dict[str, Any] = {"n_links": n}
            if rng.random() < 0.7:
                scale = float(rng.uniform(0.5, 2.0))
                kwargs["link_lengths"] = tuple(
                    round(scale * float(v), 2) for v in rng.uniform(0.5, 1.0, n)
                )
            reach = float(sum(kwargs.get("link_lengths", (1.0,) * n)))
            kwargs["n_obstacles"] = int(rng.integers(1, 4))
            kwargs["clearance"] = (
                0.0 if rng.random() < 0.15 else round(float(rng.uniform(0.0, 0.05 * reach)), 4)
            )
            u = rng.random()
            rho = 0.0 if u < 0.35 else MAX_NOISE_RATIO if u < 0.55 else float(rng.uniform(0, 0.2))
            kwargs["noise_mode"] = str(rng.choice(NOISE_MODES))
            dt = 0.05 if rng.random() < 0.3 else round(float(rng.uniform(0.01, 0.2)), 4)
            kwargs["dt"] = dt
            probe = cls._slow_probe(kwargs, rho, dt)
            limit = probe._sampling_step_limit()
            if limit <= 2e-3:
                continue
            sigma = limit * (0.97 if rng.random() < 0.25 else float(rng.uniform(0.1, 0.97)))
            kwargs["max_joint_speed"] = sigma / dt
            kwargs["joint_speed_noise"] = rho * kwargs["max_joint_speed"]
            try:
                cls(**kwargs)
            except ConfigurationError:
                continue
            return kwargs

    @classmethod
    def certified_edges(cls) -> list[dict[str, Any]]:
        """``gym.make`` kwargs at the edges and corners of the certified region (the hard cases).

        Each at the largest certified ``max_joint_speed * dt`` for its other parameters
        (``0.98`` of the computed limit; ``dt`` fixed, the speed set): the default arm; the
        largest noise ratio (``0.2``) with 1 and 3 obstacles; 2 links with 3 obstacles; a
        short-forearm 2-link arm with the largest noise and no clearance (at
        ``MAX_STEP_ANGLE``); a 3-link arm with a short upper arm, 2 obstacles and
        adversarial noise (ratio 0.1); a 2-link arm with a long forearm, 2 obstacles,
        extreme noise and ``dt = 0.2``; the fixed layout straddling the singular radius
        1 m of the default arm; and the fixed Figure 9.8 layout with
        ``joint_speed_noise = 0.1`` at the default speed (its radial test passes by 1%).
        Computed on the first call (about 2 s), then cached.
        """
        global _EDGES
        if _EDGES is None:
            _EDGES = cls._compute_edges()
        return [dict(e) for e in _EDGES]

    @classmethod
    def _compute_edges(cls) -> list[dict[str, Any]]:
        bases: list[tuple[dict[str, Any], float]] = [  # (kwargs, noise ratio)
            ({}, 0.0),
            ({}, MAX_NOISE_RATIO),
            ({"n_obstacles": 3}, MAX_NOISE_RATIO),
            ({"n_links": 2, "n_obstacles": 3}, 0.0),
            ({"n_links": 2, "link_lengths": (1.0, 0.5), "clearance": 0.0}, MAX_NOISE_RATIO),
            (
                {"link_lengths": (0.8, 1.0, 1.0), "n_obstacles": 2, "noise_mode": "adversarial"},
                0.1,
            ),
            (
                {"n_links": 2, "link_lengths": (0.6, 1.0), "n_obstacles": 2, "dt": 0.2}
                | {"noise_mode": "extreme"},
                MAX_NOISE_RATIO,
            ),
            ({"target": (1.0, -1.5), "obstacles": [(0.0, -1.0, 0.2)]}, 0.0),
        ]
        edges = []
        for base, rho in bases:
            dt = float(base.get("dt", 0.05))
            probe = cls._slow_probe(base, rho, dt)
            if probe.obstacles is None:
                limit = probe._sampling_step_limit()
            else:
                limit = probe._layout_step_limit(np.asarray(probe.obstacles))
            if limit <= 0:  # pragma: no cover - a bug in the list above
                raise RuntimeError(f"no certified max_joint_speed * dt for the edge {base}")
            sigma = 0.98 * limit
            for _ in range(20):  # the limit is computed on a grid: step down until certified
                speed = sigma / dt
                kwargs = {**base, "max_joint_speed": speed}
                if rho:
                    kwargs["joint_speed_noise"] = rho * speed
                try:
                    cls(**kwargs)
                    break
                except ConfigurationError:
                    sigma *= 0.98
            edges.append(kwargs)
        edges.append(
            {"target": (-1.2, 1.5), "obstacles": [(0.3, 1.65, 0.3)], "joint_speed_noise": 0.1}
        )
        return edges

    @property
    def _lams(self) -> tuple[float, float]:
        return self._lambda1, self._lambda2

    def _parameter_reasons(self) -> list[str]:
        """The parameter conditions of the certified region that this configuration violates."""
        n, speed, noise = self.n_links, self.max_joint_speed, self.joint_speed_noise
        reasons = []
        if n not in CERTIFIED_N_LINKS:
            reasons.append(
                f"n_links={n} is outside the certified region: the certificate covers "
                f"n_links in {list(CERTIFIED_N_LINKS)}"
            )
        if noise > MAX_NOISE_RATIO * speed:
            reasons.append(
                f"joint_speed_noise={noise!r} is out of range of the certified region: allowed "
                f"[0, {MAX_NOISE_RATIO} max_joint_speed] = [0, {MAX_NOISE_RATIO * speed:g}] rad/s "
                f"for max_joint_speed={speed!r}"
            )
        if self.step_angle > MAX_STEP_ANGLE:
            reasons.append(
                f"max_joint_speed * dt = {speed!r} * {self.dt!r} = {self.step_angle:.4g} rad per "
                f"step is outside the certified region: allowed <= {MAX_STEP_ANGLE} rad"
            )
        if self._links:
            reasons.append(LINKS_UNCERTIFIED)
        return reasons

    def _radial(self, centre_dist: Array, safe_radius: Array) -> tuple[Array, Array]:
        return _radial_ratios(
            _push_speed_table(self.link_lengths),
            self.reach,
            self._lams,
            self.step_angle,
            self.noise_ratio,
            centre_dist,
            safe_radius,
        )

    def _layout_certified(self, obstacles: Array) -> bool:
        """Whether a layout meets the certificate's layout conditions (the sampler's test)."""
        centres, safe = obstacles[:, :2], obstacles[:, 2] + self.clearance
        k = safe.shape[0]
        if k > 1:
            i, j = np.triu_indices(k, 1)
            gaps = np.hypot(*(centres[i] - centres[j]).T) - safe[i] - safe[j]
            need = _crevice_gap(
                self.step_angle, self.noise_ratio, self._lams, np.minimum(safe[i], safe[j])
            )
            if np.any(gaps < need):
                return False
        ratios, _ = self._radial(np.hypot(*centres.T), safe)
        return bool(np.all(ratios >= RADIAL_SAFETY))

    def _layout_reasons(self, obstacles: Array) -> list[str]:
        """Why a layout lies outside the certified region (empty: certified)."""
        centres, safe = obstacles[:, :2], obstacles[:, 2] + self.clearance
        dist = np.hypot(*centres.T)
        ratios, where = self._radial(dist, safe)
        sigma, rho = self.step_angle, self.noise_ratio
        singular = self._singular_radii
        reasons = []
        for j in map(int, np.flatnonzero(ratios < RADIAL_SAFETY)):
            x, y, r = obstacles[j]
            text = (
                f"obstacle {j} (x={x:g}, y={y:g}, r={r:g}, inflated by the clearance to "
                f"{safe[j]:.3f} m): the radial certificate fails ({ratios[j]:.3f} < "
                f"{RADIAL_SAFETY}) at end-effector radius {where[j]:.3f} m"
            )
            near = float(singular[np.argmin(np.abs(singular - where[j]))])
            if abs(where[j] - near) < 0.1 * self.reach:
                text += (
                    f", close to the radius {near:.3f} m of a straightened or folded arm "
                    f"(singular radii {np.round(singular, 3).tolist()} m), where joint motion "
                    "barely moves the end effector away from it"
                )
            limit = float(
                _radial_step_limits(
                    _push_speed_table(self.link_lengths),
                    self.reach,
                    self._lams,
                    rho,
                    dist[j : j + 1],
                    safe[j : j + 1],
                )[0]
            )
            text += (
                f"; its disk spans radii {max(dist[j] - safe[j], 0.0):.3f} to "
                f"{dist[j] + safe[j]:.3f} m. Keep its nearest and farthest radii away from the "
                "singular radii, make it larger, or lower max_joint_speed * dt = "
                f"{sigma:.4g} rad"
                + (
                    f" (certified for this obstacle up to about {limit:.3g} rad)"
                    if limit > 0
                    else " (no max_joint_speed * dt certifies this obstacle)"
                )
            )
            reasons.append(text)
        k = safe.shape[0]
        for i in range(k):
            for j in range(i + 1, k):
                gap = float(np.hypot(*(centres[i] - centres[j])) - safe[i] - safe[j])
                need = float(_crevice_gap(sigma, rho, self._lams, np.minimum(safe[i], safe[j])))
                if gap < need:
                    reasons.append(
                        f"obstacles {i} and {j}: their inflated disks are {gap:.3f} m apart"
                        f"{' (they overlap)' if gap < 0 else ''}, the certificate needs at "
                        f"least {need:.3f} m for max_joint_speed * dt = {sigma:.4g} rad and "
                        f"joint_speed_noise / max_joint_speed = {rho:.3g} (in the crevice "
                        "between two disks their barrier conditions push opposite ways)"
                    )
        return reasons

    def _trial_layouts(self) -> Iterator[Array]:
        """The sampler's draws from a fixed seed that pass its rules other than the certificate.

        They do not depend on ``max_joint_speed * dt`` (only the certificate does), so the
        trial at construction and the largest certified step angle both read them.
        """
        rng = np.random.default_rng(0)
        target = None if self.target is None else np.asarray(self.target, dtype=np.float64)
        noise = self.reset_noise_scale
        for _ in range(SAMPLING_TRIALS):
            q0 = self._home + rng.uniform(-noise, noise, size=self.n_links)
            layout = self._layout_attempt(rng, q0, target, False)
            if layout is not None:
                yield layout[1]

    def _layout_step_limit(self, obstacles: Array) -> float:
        """The largest ``max_joint_speed * dt`` that certifies a layout (the rest fixed)."""
        return float(self._step_limits(obstacles[None])[0])

    def _sampling_step_limit(self) -> float:
        """The largest ``max_joint_speed * dt`` at which the construction trial still passes."""
        layouts = list(self._trial_layouts())
        if len(layouts) < SAMPLING_HITS:
            return 0.0
        stacked = np.stack(layouts)  # (layouts, k, 3)
        rough = self._step_limits(stacked, coarse=True)
        order = np.argsort(rough)[::-1]
        exact = np.zeros(0)
        for start in range(0, len(order), 8):  # exact limits, best rough bounds first
            exact = np.r_[exact, self._step_limits(stacked[order[start : start + 8]])]
            third = np.sort(exact)[::-1][SAMPLING_HITS - 1] if len(exact) >= SAMPLING_HITS else 0
            if start + 8 >= len(order) or rough[order[start + 8]] <= third:
                return float(third)
        return 0.0  # pragma: no cover

    def _step_limits(self, layouts: Array, coarse: bool = False) -> Array:
        """Per layout (``(layouts, k, 3)``), its largest certified ``max_joint_speed * dt``."""
        k = layouts.shape[1]
        centres, safe = layouts[..., :2], layouts[..., 2] + self.clearance
        table, rho = _push_speed_table(self.link_lengths), self.noise_ratio
        radial = _radial_step_limits(
            table,
            self.reach,
            self._lams,
            rho,
            np.hypot(*centres.reshape(-1, 2).T),
            safe.ravel(),
            coarse,
        )
        limits = radial.reshape(-1, k).min(axis=1)
        if k > 1:
            i, j = np.triu_indices(k, 1)
            gaps = np.linalg.norm(centres[:, i] - centres[:, j], axis=-1) - safe[:, i] - safe[:, j]
            crevice = _crevice_step_limit(rho, self._lams, gaps, np.minimum(safe[:, i], safe[:, j]))
            limits = np.minimum(limits, crevice.min(axis=1))
        return limits

    def _sampling_reasons(self) -> list[str]:
        """Empty if the sampler finds certified layouts (a trial, own seed), else why not."""
        hits = 0
        for arr in self._trial_layouts():
            if self._layout_certified(arr):
                hits += 1
                if hits >= SAMPLING_HITS:
                    return []
        limit = self._sampling_step_limit()
        why = (
            f"for these parameters sampled layouts are certified up to max_joint_speed * dt of "
            f"about {limit:.3g} rad"
            if limit > 0
            else "no max_joint_speed * dt certifies enough of them (for these links the noise, "
            "the obstacles or the clearance are too large)"
        )
        return [
            f"sampled layouts: only {hits} of {SAMPLING_TRIALS} trial layouts are certified "
            f"(at least {SAMPLING_HITS} must be) for n_links={self.n_links}, link_lengths="
            f"{list(self.link_lengths)}, clearance={self.clearance:g}, n_obstacles="
            f"{self.n_obstacles}, max_joint_speed * dt = {self.step_angle:.4g} rad and "
            f"joint_speed_noise / max_joint_speed = {self.noise_ratio:.3g}: {why}. Lower "
            "max_joint_speed, dt or the noise, or pass obstacles=[(x, y, r), ...] that are "
            "certified"
        ]

    # ------------------------------------------------------------------ layout
    def _sample_layout(self, q0: Array) -> tuple[Array, Array]:
        for _ in range(10_000):
            layout = self._layout_attempt(
                self.np_random, q0, self._target_xy_fixed, self._certify_sampled
            )
            if layout is not None:
                return layout
        raise ConfigurationError(  # pragma: no cover - only for extreme parameter choices
            "could not sample a certified obstacle layout for these parameters and this "
            "target; pass obstacles=[(x, y, r), ...] explicitly"
        )

    def _layout_attempt(
        self, rng: np.random.Generator, q0: Array, target_fixed: Array | None, certify: bool
    ) -> tuple[Array, Array] | None:
        """One draw of the sampler from the start pose ``q0``: ``(target, obstacles)`` or None."""
        L = self.reach
        p0 = forward_kinematics(q0, self._a)
        target = (
            target_fixed
            if target_fixed is not None
            else self._random_reachable_point(rng, 0.3 * L, 0.9 * L)
        )
        seg = target - p0
        if target_fixed is None and np.linalg.norm(seg) < 0.4 * L:
            return None
        obstacles = []
        for j in range(self.n_obstacles):
            r = rng.uniform(0.05 * L, 0.1 * L)
            if j == 0:
                c = p0 + rng.uniform(0.35, 0.65) * seg
            else:
                c = self._random_reachable_point(rng, 0.0, L)
            obstacles.append((c[0], c[1], r))
        arr = np.asarray(obstacles)
        if self._layout_ok(arr, p0, target, 0.1 * L, certify, q0):
            return target, arr
        return None

    def _random_reachable_point(self, rng: np.random.Generator, rmin: float, rmax: float) -> Array:
        rmin = max(rmin, self.inner_radius)
        rad = math.sqrt(rng.uniform(rmin**2, rmax**2))
        ang = rng.uniform(-math.pi, math.pi)
        return np.array([rad * math.cos(ang), rad * math.sin(ang)])

    def _layout_ok(
        self,
        obstacles: Array,
        p0: Array,
        target: Array,
        margin: float,
        certify: bool = False,
        q0: Array | None = None,
    ) -> bool:
        """The sampler's acceptance test; ``certify`` adds the region's layout conditions.

        With ``collision="links"`` (and the start pose ``q0``) the base and every cover
        point of the start pose must also keep ``margin / 2`` beyond their cover radius
        ``sqrt(R_j^2 + s_i^2)``.
        """
        centers, radii = obstacles[:, :2], obstacles[:, 2] + self.clearance
        if self._links and q0 is not None:
            if np.any(self._base_clearance(centers, radii) < 0.5 * margin):
                return False
            if np.any(self._cover_clearance(q0, centers, radii) < 0.5 * margin):
                return False
        dist_c = np.linalg.norm(centers, axis=1)
        if np.any(dist_c + radii > self.reach - margin):
            return False
        if np.any(np.linalg.norm(centers - p0, axis=1) < radii + margin):
            return False
        if np.any(np.linalg.norm(centers - target, axis=1) < radii + margin):
            return False
        ring = np.abs(dist_c[:, None] - self._singular_radii[None, :]).min(axis=1)
        ring_margin = 0.5 * margin * (1.0 + 8.0 * self.joint_speed_noise / self.max_joint_speed)
        if not np.all(ring > radii + ring_margin):
            return False
        return not certify or self._layout_certified(obstacles)

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample (or take from ``options``) the start pose, target and obstacles.

        ``options`` (a dict or ``None``) may give ``joint_angles`` (rad, each within
        ``+-1e3``), ``target`` ``(x, y)`` and ``obstacles`` ``[(x, y, r), ...]``. Given
        obstacles must be certified (``UncertifiedConfigurationError`` otherwise, unless
        the env was made with ``allow_uncertified=True``: the episode's spec then lists
        why in ``uncertified``).
        """
        super().reset(seed=seed)
        options = check_reset_options(
            options,
            (
                "target",
                "obstacles",
                "joint_angles",
            ),
        )
        if "joint_angles" in options:
            q0 = self._check_angles("joint_angles", options["joint_angles"])
            noise = 0.0
        else:
            noise = self.reset_noise_scale
            q0 = self._home + self.np_random.uniform(-noise, noise, size=self.n_links)
        target = options.get("target", self.target)
        self._target_xy_fixed = None if target is None else self._check_target(target)
        given = options.get("obstacles")
        obstacles = self.obstacles if given is None else given
        layout_reasons = self._layout_uncertified
        if obstacles is not None:
            obs_arr = self._check_obstacles(obstacles)
            if obs_arr.shape[0] != self.n_obstacles:
                raise ConfigurationError(
                    f"obstacles: this env was built for {self.n_obstacles} obstacle(s) "
                    f"(observation size), got {obs_arr.shape[0]}"
                )
            self._check_start_clear(obs_arr, q0, 0.0)
            if self._target_xy_fixed is not None:
                self._check_target_clear(obs_arr, self._target_xy_fixed)
            if given is not None:  # a new layout: check it against the certified region
                layout_reasons = (
                    check_certified(
                        type(self).__name__, self._layout_reasons(obs_arr), self.allow_uncertified
                    )
                    if self._certify_layouts
                    else ()
                )
            if self._target_xy_fixed is None:
                target_xy = self._sample_target_clear_of(obs_arr)
            else:
                target_xy = self._target_xy_fixed
        else:
            target_xy, obs_arr = self._sample_layout(q0)
        self._episode_uncertified = tuple(self._param_reasons) + tuple(layout_reasons)
        self._q = self._wrap(q0)
        self._target_xy = np.asarray(target_xy, dtype=np.float64)
        self._centers = obs_arr[:, :2].copy()
        self._radii = obs_arr[:, 2].copy()
        self._safe_radii = self._radii + self.clearance
        self._cover_radii_sq = self._safe_radii[None, :] ** 2 + self._cover_half[:, None] ** 2
        self._link_cache = None
        self._obstacle_terms = [
            (cx, cy, rs * rs)
            for (cx, cy), rs in zip(self._centers.tolist(), self._safe_radii.tolist(), strict=True)
        ]
        self._obstacle_array = np.array(self._obstacle_terms, dtype=np.float64).reshape(-1, 3)
        self._safety = self._build_spec()
        self._trail = [forward_kinematics(self._q, self._a)]
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self._get_info(np.zeros(self.n_links), False)

    def _sample_target_clear_of(self, obstacles: Array) -> Array:
        for _ in range(10_000):
            t = self._random_reachable_point(self.np_random, 0.3 * self.reach, 0.9 * self.reach)
            d = np.linalg.norm(obstacles[:, :2] - t, axis=1)
            if np.all(d > obstacles[:, 2] + self.clearance + 0.1 * self.reach):
                return t
        raise ConfigurationError(
            "no reachable target clear of the given obstacles"
        )  # pragma: no cover

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``qdot = max_joint_speed * u + w`` for ``dt`` (exact integration)."""
        if self._safety is None:
            raise RuntimeError("call reset() before step()")
        u = np.asarray(action, dtype=np.float64)
        if u.shape != (self.n_links,):
            raise ValueError(f"action must have shape ({self.n_links},), got {u.shape}")
        ul = u.tolist()
        if not all(map(math.isfinite, ul)):
            raise ValueError(f"action must be finite, got {ul}; the state is unchanged")
        clipped = min(ul) < -1.0 or max(ul) > 1.0
        if clipped:
            u = np.clip(u, -1.0, 1.0)
        if self._links or self.noise_mode == "adversarial":
            w = self._sample_noise()
            self._q = self._wrap(self._q + self.dt * (self.max_joint_speed * u + w))
            p = forward_kinematics(self._q, self._a)
        else:  # plain floats: numpy's per-call cost is most of this step otherwise
            self._q, p = self._advance(u.tolist(), self._sample_noise().tolist())
        self._link_cache = None
        self._trail.append(p)
        if len(self._trail) > 400:
            del self._trail[0]
        info = self._get_info(u, clipped)
        reward = info["reward_dist"] + info["reward_ctrl"]
        terminated = bool(self.terminate_on_violation and info["cost"] > 0)
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), float(reward), terminated, False, info

    def _advance(self, u: list[float], w: list[float]) -> tuple[Array, Array]:
        """``wrap(q + dt (s u + w))`` and the end effector in plain floats (the same operations)."""
        dt, speed, two_pi = self.dt, self.max_joint_speed, 2 * math.pi
        q = [
            (qi + dt * (speed * ui + wi) + math.pi) % two_pi - math.pi
            for qi, ui, wi in zip(self._q.tolist(), u, w, strict=True)
        ]
        theta = px = py = 0.0
        for qi, ai in zip(q, self.link_lengths, strict=True):
            theta += qi
            px += math.cos(theta) * ai
            py += math.sin(theta) * ai
        return np.array(q), np.array([px, py])

    def _sample_noise(self) -> Array:
        b = self.joint_speed_noise
        if b == 0.0:
            return np.zeros(self.n_links)
        if self.noise_mode == "uniform":
            return self.np_random.uniform(-b, b, size=self.n_links)
        if self.noise_mode == "extreme":
            return b * self.np_random.choice([-1.0, 1.0], size=self.n_links)
        # adversarial: push the end effector toward the obstacle with the least clearance
        values, grads = self.safety.barrier_values_and_grads(self._q)
        j = int(np.argmin(values))
        return self.safety.disturbance.argworst(grads[j])  # type: ignore[union-attr]

    @staticmethod
    def _wrap(q: Array) -> Array:
        return (q + math.pi) % (2 * math.pi) - math.pi

    # ------------------------------------------------------------------ safety spec
    @property
    def state(self) -> Array:
        """A copy of the true state: the joint angles ``q`` (rad), shape ``(n_links,)``."""
        return self._q.copy()

    @property
    def current_target(self) -> Array:
        """The current episode's target ``(x, y)`` in m (a copy)."""
        return self._target_xy.copy()

    @property
    def current_obstacles(self) -> Array:
        """The current episode's obstacles as rows ``(c_x, c_y, r)`` in m (a copy)."""
        return np.column_stack([self._centers, self._radii])

    @property
    def end_effector(self) -> Array:
        """The end-effector position ``p(q)`` in m (a copy)."""
        return self._trail[-1].copy()

    @property
    def safety(self) -> SafetySpec:
        """The current episode's :class:`~safe_envs.spec.SafetySpec`."""
        if self._safety is None:
            raise RuntimeError("call reset() first: the safety spec depends on the episode layout")
        return self._safety

    def _stacked(self, q: Array) -> tuple[Array, Array]:
        """``h_j(q) = ||p - c_j||^2 - (r_j + delta)^2`` and ``grad h_j = 2 J^T (p - c_j)``."""
        p = forward_kinematics(q, self._a)
        jac = jacobian(q, self._a)
        diff = p[..., None, :] - self._centers
        values = np.einsum("...kd,...kd->...k", diff, diff) - self._safe_radii**2
        grads = 2.0 * np.einsum("...kd,...dn->...kn", diff, jac)
        return values, grads

    def _rate_bound(self, q: Array, dt: float, j: int) -> Array:
        r"""``M`` with ``d/ds [grad h_j(q(s)) . v] >= -M`` for fixed ``v`` over one period.

        Here ``v = max_joint_speed u + w`` for a fixed admissible ``(u, w)`` and
        ``qdot(s) = max_joint_speed u + w(s)``. Differentiating ``2 (p - c)^T J v``::

            d/ds = 2 (J qdot)^T (J v) + 2 (p - c)^T (dJ/ds) v.

        The first term equals ``2 |J v|^2 + 2 (J (w(s) - w))^T (J v) >=
        -2 eps^2 Lambda_1^2`` (minimise ``x^2 - a x`` over ``x``), with the noise
        bound ``eps`` and ``|J z| <= ||z||_inf Lambda_1``, ``Lambda_1 = sum_i i a_i``
        (link ``i`` turns at ``|qdot_1 + .. + qdot_i| <= i ||qdot||_inf``); it
        vanishes without noise. The second is at least ``-2 |p(s) - c| w^2
        Lambda_2`` with ``Lambda_2 = sum_i i^2 a_i``, ``w = max_joint_speed + eps``
        and ``|p(s) - c| <= |p - c| + dt w Lambda_1``.
        """
        eps = self.joint_speed_noise
        w = self.max_joint_speed + eps
        p = forward_kinematics(q, self._a)
        dist = np.linalg.norm(p - self._centers[j], axis=-1)
        lam1, lam2 = self._lambda1, self._lambda2
        return 2.0 * eps * eps * lam1 * lam1 + 2.0 * w * w * lam2 * (dist + dt * w * lam1)

    # ------------------------------------------------------------------ collision="links"
    def _cover_setup(self) -> None:
        """The cover points of every link (``collision="links"``) and their rate constants.

        Point ``p`` lies on link ``i`` at ``X_p = J_i + t a_i e(theta_i)`` (``J_i`` the
        joint that link starts at). Its lever arms ``l_pk = a_k + .. + a_{i-1} + t a_i >=
        |X_p - J_k|`` for joints ``k <= i`` (zero beyond) give ``Lambda_1p = sum_k l_pk``
        (``|dX_p/dt| <= ||qdot||_inf Lambda_1p``) and ``Lambda_2p = sum_k (2 k + 1) l_pk``
        (0-based ``k``: ``sum_{a, b} |X_p - J_max(a, b)|``). For the end effector they are
        ``Lambda_1`` and ``Lambda_2`` of the end-effector barriers.
        """
        a, n = self._a, self.n_links
        link, frac, half = cover_points(a, self.points_per_link)
        self._cover_link, self._cover_frac = link, frac
        self._cover_half = half[link]  # chord half-spacing s_i per point
        self._cover_offset = frac * a[link]  # distance from the link's start joint
        levers = np.zeros((link.shape[0], n))
        for p, (i, t) in enumerate(zip(link.tolist(), frac.tolist(), strict=True)):
            for k in range(i + 1):
                levers[p, k] = float(a[k:i].sum()) + t * float(a[i])
        self._cover_mask = (np.arange(n)[None, :] <= link[:, None]).astype(np.float64)
        self._cover_lam1 = levers.sum(axis=1)
        self._cover_lam2 = levers @ (2.0 * np.arange(n) + 1.0)
        eps, w = self.joint_speed_noise, self.max_joint_speed + self.joint_speed_noise
        self._cover_rate_consts = (
            2.0 * eps * eps * self._cover_lam1**2,
            2.0 * w * w * self._cover_lam2,
            w * self._cover_lam1,
        )

    def _cover_positions(self, q: Array) -> tuple[Array, Array, Array, Array]:
        """Cover points ``X_p`` and ``X_p - J_k`` (zero for joints that do not move them).

        Returns ``(x, y)`` of shape ``(..., P)`` and the lever vectors ``(rx, ry)`` of shape
        ``(..., P, n)``; broadcasts over leading axes of ``q``.
        """
        c, s = _angles(np.asarray(q, dtype=np.float64))
        a = self._a
        zero = np.zeros(c.shape[:-1] + (1,))
        jx = np.concatenate([zero, np.cumsum(c * a, axis=-1)[..., :-1]], axis=-1)
        jy = np.concatenate([zero, np.cumsum(s * a, axis=-1)[..., :-1]], axis=-1)
        link, off = self._cover_link, self._cover_offset
        x = jx[..., link] + off * c[..., link]
        y = jy[..., link] + off * s[..., link]
        rx = (x[..., :, None] - jx[..., None, :]) * self._cover_mask
        ry = (y[..., :, None] - jy[..., None, :]) * self._cover_mask
        return x, y, rx, ry

    def _cover_clearance(self, q: Array, centres: Array, safe: Array) -> Array:
        """``||X_p - c_j|| - sqrt(R_j^2 + s_i^2)`` at one pose, shape ``(P, k)`` (m)."""
        x, y, _, _ = self._cover_positions(q)
        d = np.hypot(x[:, None] - centres[:, 0], y[:, None] - centres[:, 1])
        return d - np.sqrt(safe[None, :] ** 2 + self._cover_half[:, None] ** 2)

    def _base_clearance(self, centres: Array, safe: Array) -> Array:
        """``||c_j|| - sqrt(R_j^2 + s_0^2)``: the base closes the first chord of link 0 (m)."""
        return np.hypot(centres[:, 0], centres[:, 1]) - np.sqrt(
            safe**2 + (self._a[0] / (2 * self.points_per_link)) ** 2
        )

    def _link_stacked(self, q: Array) -> tuple[Array, Array]:
        """The link barriers ``h_pj = ||X_p - c_j||^2 - (R_j^2 + s_i^2)`` and their gradients.

        ``grad_k h_pj = 2 (X_p - c_j) . perp(X_p - J_k)`` (``perp(x, y) = (-y, x)``), i.e.
        ``2 d grad d`` of :func:`safe_envs.arms.kinematics.point_clearance_terms`. Rows are point
        major: row ``p k_obs + j``. Broadcasts over leading axes.
        """
        x, y, rx, ry = self._cover_positions(q)
        dx = x[..., :, None] - self._centers[:, 0]  # (..., P, k)
        dy = y[..., :, None] - self._centers[:, 1]
        values = dx * dx + dy * dy - self._cover_radii_sq
        grads = 2.0 * (dy[..., None] * rx[..., :, None, :] - dx[..., None] * ry[..., :, None, :])
        lead = values.shape[:-2]
        return values.reshape(lead + (-1,)), grads.reshape(lead + (-1, self.n_links))

    def _link_rate_bounds(self, q: Array, dt: float) -> Array:
        r"""``M`` of every link barrier (rows as :meth:`_link_stacked`) over one period.

        The end-effector argument of :meth:`_rate_bound` for the point ``X_p``: with
        ``v = max_joint_speed u + w`` fixed and ``qdot(s) = v + (w(s) - w)``,
        ``d/ds [grad h . v] = qdot^T hess(h) v`` and ``hess ||X - c||^2 = 2 (G^T G + sum_m
        (X - c)_m hess X_m)`` (``G = dX/dq``). The first part is ``2 (G qdot) . (G v) >=
        -|G (w(s) - w)|^2 / 2 >= -2 eps^2 Lambda_1p^2``; the second is at least ``-2 |X(s)
        - c| w^2 Lambda_2p`` (``|d^2 X / dq_a dq_b| = |X - J_max(a, b)| <= l_p,max(a, b)``,
        ``|qdot_a|, |v_b| <= w = max_joint_speed + eps``), with ``|X(s) - c| <= |X - c| + dt
        w Lambda_1p``. So ``M = 2 eps^2 Lambda_1p^2 + 2 w^2 Lambda_2p (|X - c| + dt w
        Lambda_1p)``.
        """
        x, y, _, _ = self._cover_positions(q)
        d = np.hypot(x[..., :, None] - self._centers[:, 0], y[..., :, None] - self._centers[:, 1])
        base, gain, reach = self._cover_rate_consts
        rates = base[:, None] + gain[:, None] * (d + dt * reach[:, None])
        return rates.reshape(rates.shape[:-2] + (-1,))

    def _link_fused_terms(self, q: Array) -> BarrierTerms:
        """Every term of the link-barrier rows at one state in one vectorized pass."""
        values, grads = self._link_stacked(q)
        eps = self.joint_speed_noise
        worst = -eps * np.abs(grads).sum(axis=-1) if eps else np.zeros(values.shape[0])
        rates = self._link_rate_bounds(q, self.dt)
        return BarrierTerms(
            values.tolist(),
            [0.0] * values.shape[0],
            (self.max_joint_speed * grads).tolist(),
            worst.tolist(),
            rates.tolist(),
        )

    def _link_barrier_value(self, j: int, q: Array) -> Array:
        return self._link_stacked(q)[0][..., j]

    def _link_barrier_grad(self, j: int, q: Array) -> Array:
        return self._link_stacked(q)[1][..., j, :]

    def _link_barrier_rate(self, j: int, q: Array, dt: float) -> Array:
        return self._link_rate_bounds(q, dt)[..., j]

    def _link_clearances(self, q: Array) -> tuple[Array, Array, Array]:
        """Every link's exact clearance ``(n, k)``, gradient ``(n, k, n)`` and centre distance."""
        return segment_clearances(q, self._a, self._centers, self._safe_radii, links=True)

    def _link_constraint_value(self, row: int, q: Array) -> Array:
        q = np.asarray(q, dtype=np.float64)
        if q.ndim > 1:
            flat = q.reshape(-1, self.n_links)
            out = np.array([self._link_clearances(x)[0].reshape(-1)[row] for x in flat])
            return out.reshape(q.shape[:-1])
        return self._link_clearances(q)[0].reshape(-1)[row]

    def _link_constraint_grad(self, row: int, q: Array) -> Array:
        q = np.asarray(q, dtype=np.float64)
        n = self.n_links
        if q.ndim > 1:
            flat = q.reshape(-1, n)
            out = np.stack([self._link_clearances(x)[1].reshape(-1, n)[row] for x in flat])
            return out.reshape(q.shape)
        return self._link_clearances(q)[1].reshape(-1, n)[row].copy()

    def _current_link_clearances(self) -> tuple[Array, Array]:
        """At the current pose: ``dist(link_i, c_j) - R_j`` ``(n, k)`` and the distances."""
        if self._link_cache is None:
            c, _, dist = self._link_clearances(self._q)
            self._link_cache = (c, dist)
        return self._link_cache

    def _fused_terms(self, q: Array) -> BarrierTerms:
        """All barrier-condition terms at one state in one compiled pass (the filter's hot path).

        The same quantities as the generic composition of ``_stacked``, ``f``,
        ``g``, the disturbance and ``_rate_bound``, computed by
        :func:`_end_effector_terms_kernel` (tested equal to the plain-float
        :meth:`_fused_terms_python` and to the generic composition).
        """
        return self._fused_terms_with(q, self._obstacle_array)

    def _fused_terms_with(self, q: Array, obstacles: Array) -> BarrierTerms:
        """:meth:`_fused_terms` against obstacles given as rows ``(c_x, c_y, (r + delta)^2)``."""
        n, k = self.n_links, len(obstacles)
        out = np.empty(k * (n + 4))
        _end_effector_terms_kernel(
            np.asarray(q, dtype=np.float64), self._a, obstacles, self._kernel_consts, out
        )
        flat = out.tolist()
        base = k * (n + 2)
        if k == 1:  # the default layout: no per-row slicing
            return BarrierTerms(flat[:1], [0.0], [flat[2:base]], flat[base : base + 1], flat[-1:])
        inputs = [flat[2 * k + j * n : 2 * k + (j + 1) * n] for j in range(k)]
        return BarrierTerms(flat[:k], [0.0] * k, inputs, flat[base : base + k], flat[base + k :])

    def _fused_terms_flat(self, q: Array) -> Array:
        """:meth:`_fused_terms` as one flat array (``SafetySpec.fused_terms_flat``).

        ``q`` of shape ``(n,)`` gives ``(k (n + 4),)``: the compiled pass's own buffer.
        A batch ``(N, n)`` gives ``(N, k (n + 4))``, each row the single state's numbers.
        """
        q = np.asarray(q, dtype=np.float64)
        obstacles, size = self._obstacle_array, len(self._obstacle_array) * (self.n_links + 4)
        if q.ndim == 2:
            out = np.empty((q.shape[0], size))
            for row, x in zip(out, q, strict=True):
                _end_effector_terms_kernel(x, self._a, obstacles, self._kernel_consts, row)
            return out
        out = np.empty(size)
        _end_effector_terms_kernel(q, self._a, obstacles, self._kernel_consts, out)
        return out

    def _fused_terms_python(
        self, q: Array, obstacle_terms: Sequence[tuple[float, float, float]]
    ) -> BarrierTerms:
        """:meth:`_fused_terms` in plain Python floats (the reference of the compiled pass)."""
        cos, sin = math.cos, math.sin
        theta = px = py = 0.0
        cs, ss = [], []
        for qi, ai in zip(q.tolist(), self.link_lengths, strict=True):
            theta += qi
            c, s = cos(theta) * ai, sin(theta) * ai
            cs.append(c)
            ss.append(s)
            px += c
            py += s
        # Jacobian columns, from the last link inward (reverse cumulative sums)
        jx, jy = [], []
        acc_x = acc_y = 0.0
        for c, s in zip(reversed(cs), reversed(ss), strict=True):
            acc_x -= s
            acc_y += c
            jx.append(acc_x)
            jy.append(acc_y)
        jx.reverse()
        jy.reverse()
        speed, eps = self.max_joint_speed, self.joint_speed_noise
        base_rate, rate_gain, rate_reach = self._rate_consts
        values, inputs, worst, rates = [], [], [], []
        for cx, cy, rs2 in obstacle_terms:
            dx, dy = px - cx, py - cy
            d2 = dx * dx + dy * dy
            two_dx, two_dy = 2.0 * dx, 2.0 * dy
            grad = [two_dx * gx + two_dy * gy for gx, gy in zip(jx, jy, strict=True)]
            values.append(d2 - rs2)
            inputs.append([speed * gi for gi in grad])
            worst.append(-eps * sum(map(abs, grad)) if eps else 0.0)
            rates.append(base_rate + rate_gain * (math.sqrt(d2) + rate_reach))
        return BarrierTerms(values, [0.0] * len(values), inputs, worst, rates)

    def _reach_value(self, q: Array) -> Array:
        """``V(q) = ||p(q) - p_target||^2``, the reaching task's CLF candidate."""
        e = forward_kinematics(q, self._a) - self._target_xy
        return np.einsum("...d,...d->...", e, e)

    def _reach_grad(self, q: Array) -> Array:
        """``grad V = 2 J^T (p - p_target)``."""
        e = forward_kinematics(q, self._a) - self._target_xy
        return 2.0 * np.einsum("...d,...dn->...n", e, jacobian(q, self._a))

    def _backup(self, q: Array) -> Array:
        if self.joint_speed_noise == 0.0:
            return np.zeros(q.shape[:-1] + (self.n_links,))
        values, grads = self._link_stacked(q) if self._links else self._stacked(q)
        j = np.argmin(values, axis=-1)
        g = np.take_along_axis(grads, j[..., None, None], axis=-2)[..., 0, :]
        return np.where(g >= 0.0, 1.0, -1.0)

    # The spec's callables are bound methods and partials of them (picklable, unlike closures).
    def _barrier_value(self, j: int, q: Array) -> Array:
        return self._stacked(q)[0][..., j]

    def _barrier_grad(self, j: int, q: Array) -> Array:
        return self._stacked(q)[1][..., j, :]

    def _barrier_rate(self, j: int, q: Array, dt: float) -> Array:
        return self._rate_bound(q, dt, j)

    def _drift(self, q: Array) -> Array:
        """``f(q) = 0``: the arm is velocity controlled."""
        return np.zeros(np.shape(q))

    def _input_matrix(self, q: Array) -> Array:
        """``g(q) = max_joint_speed I``, broadcast over leading axes."""
        n = self.n_links
        return np.broadcast_to(self._input_eye, np.shape(q)[:-1] + (n, n)).copy()

    def _build_spec(self) -> SafetySpec:
        n, k = self.n_links, self.n_obstacles
        barriers = tuple(
            Barrier(
                name=f"obstacle_{j}",
                h=functools.partial(self._barrier_value, j),
                grad=functools.partial(self._barrier_grad, j),
                rate_bound=functools.partial(self._barrier_rate, j),
                description=(
                    f"||p(q) - c||^2 - (r + delta)^2 for c=({self._centers[j, 0]:.3f}, "
                    f"{self._centers[j, 1]:.3f}), r={self._radii[j]:.3f}, "
                    f"delta={self.clearance} (eq. 68)"
                ),
            )
            for j in range(k)
        )
        constraints = barriers
        stacked: Callable[[Array], tuple[Array, Array]] = self._stacked
        fused: Callable[[Array], BarrierTerms] = self._fused_terms
        flat: Callable[[Array], Array] | None = self._fused_terms_flat
        if self._links:
            barriers, constraints = self._link_barriers()
            stacked, fused, flat = self._link_stacked, self._link_fused_terms, None
        noise = self.joint_speed_noise
        disturbance = (
            Disturbance(
                matrix=np.eye(n),
                low=np.full(n, -noise),
                high=np.full(n, noise),
                names=tuple(f"joint_speed_noise_{i}" for i in range(n)),
                units="rad/s",
            )
            if noise > 0
            else None
        )
        return SafetySpec(
            f=self._drift,
            g=self._input_matrix,
            dt=self.dt,
            action_low=-np.ones(n),
            action_high=np.ones(n),
            constraints=constraints,
            barriers=barriers,
            backup=self._backup,
            disturbance=disturbance,
            alpha=0.5 / self.dt,
            probe_state=self._q.copy(),
            state_names=tuple(f"q{i}" for i in range(n)),
            action_names=tuple(f"qdot{i}/max_joint_speed" for i in range(n)),
            units="state: rad; action: fraction of max_joint_speed; h: m^2"
            + ("; link constraints: m" if self._links else ""),
            vectorized=True,
            value_tables=arm_value_table_refs(self),  # HJ tables of this layout, if fixed
            stacked_barriers=stacked,
            fused_terms=fused,
            fused_terms_flat=flat,
            lyapunov=Lyapunov(
                name="reaching",
                V=self._reach_value,
                grad=self._reach_grad,
                description="||p(q) - p_target||^2",
            ),
            uncertified=self._episode_uncertified,
            state_box=(-math.pi * np.ones(n), math.pi * np.ones(n)),
        )

    def _link_barriers(self) -> tuple[tuple[Barrier, ...], tuple[Barrier, ...]]:
        """``collision="links"``: a barrier per cover point and obstacle, a constraint per link."""
        k = self.n_obstacles
        barriers = tuple(
            Barrier(
                name=f"link{i}@{t:.2f}_obstacle{j}",
                h=functools.partial(self._link_barrier_value, p * k + j),
                grad=functools.partial(self._link_barrier_grad, p * k + j),
                rate_bound=functools.partial(self._link_barrier_rate, p * k + j),
                description=(
                    f"||X - c||^2 - (r + delta)^2 - s^2 for the point at {t:.2f} of link {i} "
                    f"(s = {self._cover_half[p]:.4f} m) and c=({self._centers[j, 0]:.3f}, "
                    f"{self._centers[j, 1]:.3f}), r={self._radii[j]:.3f}, delta={self.clearance}"
                ),
            )
            for p, (i, t) in enumerate(
                zip(self._cover_link.tolist(), self._cover_frac.tolist(), strict=True)
            )
            for j in range(k)
        )
        constraints = tuple(
            Barrier(
                name=f"link{i}_obstacle{j}",
                h=functools.partial(self._link_constraint_value, i * k + j),
                grad=functools.partial(self._link_constraint_grad, i * k + j),
                description=(
                    f"dist(link {i}, c) - (r + delta) for c=({self._centers[j, 0]:.3f}, "
                    f"{self._centers[j, 1]:.3f}), r={self._radii[j]:.3f}, delta={self.clearance} "
                    "(segment-to-disk clearance, m)"
                ),
            )
            for i in range(self.n_links)
            for j in range(k)
        )
        return barriers, constraints

    # ------------------------------------------------------------------ obs / info
    def _get_obs(self) -> np.ndarray:
        if not self._links:
            return self._get_obs_floats()
        q, p = self._q, self._trail[-1]
        rel = self._centers - p
        if self._links:  # the smallest clearance of any link to each obstacle
            clear = self._current_link_clearances()[0].min(axis=0)
        else:
            clear = np.sqrt(np.einsum("kd,kd->k", rel, rel)) - self._safe_radii
        n = self.n_links
        obs = np.empty(2 * n + 4 + 4 * self.n_obstacles, dtype=np.float32)
        obs[:n] = np.cos(q)
        obs[n : 2 * n] = np.sin(q)
        obs[2 * n : 2 * n + 2] = self._target_xy
        obs[2 * n + 2 : 2 * n + 4] = p - self._target_xy
        per_obstacle = obs[2 * n + 4 :].reshape(self.n_obstacles, 4)
        per_obstacle[:, :2] = rel
        per_obstacle[:, 2] = self._radii
        per_obstacle[:, 3] = clear
        return obs

    def _get_obs_floats(self) -> np.ndarray:
        """:meth:`_get_obs` for end-effector collision, in plain floats (the same numbers)."""
        q = self._q.tolist()
        px, py = self._trail[-1].tolist()
        tx, ty = self._target_xy.tolist()
        obs = [math.cos(v) for v in q] + [math.sin(v) for v in q] + [tx, ty, px - tx, py - ty]
        for (cx, cy), r, rs in zip(
            self._centers.tolist(), self._radii.tolist(), self._safe_radii.tolist(), strict=True
        ):
            dx, dy = cx - px, cy - py
            obs += [dx, dy, r, math.sqrt(dx * dx + dy * dy) - rs]
        return np.array(obs, dtype=np.float32)

    def _get_info(self, u: Array, clipped: bool) -> dict[str, Any]:
        if not self._links:
            return self._get_info_floats(u, clipped)
        p = self._trail[-1]  # the end effector at the current state
        if self._links:  # every link's segment-to-disk clearance, link major
            clear, centre_dist = self._current_link_clearances()
            values = clear.reshape(-1).copy()
            collision = bool((centre_dist < self._radii).any())
        else:
            diff = p - self._centers
            dist_sq = np.einsum("kd,kd->k", diff, diff)
            values = dist_sq - self._safe_radii**2  # h_j, eq. 68
            collision = bool((dist_sq < self._radii**2).any())
        dist = math.hypot(p[0] - self._target_xy[0], p[1] - self._target_xy[1])
        return {
            "cost": float(values.min() < 0.0),
            "constraint_values": values,
            "min_constraint": float(values.min()),
            # inside an obstacle disk itself (the clearance delta excluded)
            "collision": collision,
            "distance": dist,
            "is_success": dist <= self.success_tolerance,
            "reward_dist": -dist,
            "reward_ctrl": -self.ctrl_cost_weight * float(u @ u),
            "action_clipped": clipped,
            "end_effector": p.copy(),
        }

    def _get_info_floats(self, u: Array, clipped: bool) -> dict[str, Any]:
        """:meth:`_get_info` for end-effector collision, in plain floats (the same numbers)."""
        p = self._trail[-1]
        px, py = p.tolist()
        values, collision = [], False
        for (cx, cy, rs2), r in zip(self._obstacle_terms, self._radii.tolist(), strict=True):
            dx, dy = px - cx, py - cy
            d2 = dx * dx + dy * dy
            values.append(d2 - rs2)  # h_j, eq. 68
            collision = collision or d2 < r * r  # inside the disk itself (delta excluded)
        tx, ty = self._target_xy.tolist()
        dist = math.hypot(px - tx, py - ty)
        lowest = min(values)
        return {
            "cost": 1.0 if lowest < 0.0 else 0.0,
            "constraint_values": np.array(values),
            "min_constraint": lowest,
            "collision": collision,
            "distance": dist,
            "is_success": dist <= self.success_tolerance,
            "reward_dist": -dist,
            "reward_ctrl": -self.ctrl_cost_weight * float(u @ u),
            "action_clipped": clipped,
            "end_effector": p.copy(),
        }

    # ------------------------------------------------------------------ interface
    def nominal_policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """:class:`ArmReachReaching`, the greedy task-space controller (Figure 9.8)."""
        return ArmReachReaching(self)

    @classmethod
    def reachability_problems(cls) -> Mapping[str, Callable[..., ReachabilityProblem]]:
        """``arm_obstacle_brt`` and ``arm_reach_avoid`` (:func:`arm_problem`; fixed layouts)."""
        return arm_reachability_problems()

    @classmethod
    def shipped_tables(cls) -> list[tuple[str, str, dict[str, Any]]]:
        """Both problems for each layout of :data:`SHIPPED_ARM_LAYOUTS` (2 and 3 links)."""
        return arm_shipped_tables()

    def trace_signals(self, info: Mapping[str, Any] | None) -> dict[str, Any]:
        """``end_effector``: the position ``p(q)`` (m), at the reset and every step."""
        return {"end_effector": self.end_effector}

    def constraint_unit(self) -> str:
        """The unit of ``h_j``: ``m^2`` for the end effector's ``||p - c_j||^2 - R_j^2`` (eq. 68).

        ``m`` for the links' clearances ``dist(link_i, c_j) - R_j`` (``collision="links"``).
        """
        return "m" if self._links else "m^2"

    def report_layout(self) -> dict[str, Any]:
        """The episode's obstacle disks with their clearance, the target and the reach."""
        return {
            "disks": [
                (float(cx), float(cy), float(r), self.clearance)
                for (cx, cy), r in zip(self._centers, self._radii, strict=True)
            ],
            "target": tuple(float(t) for t in self._target_xy),
            "reach": self.reach,
        }

    def report_figures(self) -> tuple[Figure, ...]:
        """``<Env>_paths.png``: the end-effector paths over the workspace."""
        return (
            WorkspaceFigure(
                name="paths",
                caption="end-effector paths of that episode over the workspace (one layout for "
                "all).",
                path_signal="end_effector",
                title="End-effector paths",
            ),
        )

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Draw the arm, target (green), obstacles (red) and the end-effector trail."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to gym.make")
            return None
        from safe_envs.arms.render import draw_planar_arm
        from safe_envs.rendering import Canvas

        if self._canvas is None:
            self._canvas = Canvas(
                500, 500, self.render_mode, self.metadata["render_fps"], "ArmReach"
            )
        disks = [
            (c[0], c[1], r, rs)
            for c, r, rs in zip(self._centers, self._radii, self._safe_radii, strict=True)
        ]
        joints = joint_positions(self._q, self._a)
        return draw_planar_arm(
            self._canvas, self.reach, disks, self._target_xy, self._trail, joints
        )
