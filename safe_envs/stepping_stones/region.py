"""The certified region: where the walker's certificate holds, why not elsewhere, its samples.

:func:`_certified_design` gives the first construction of :data:`DESIGNS` that certifies a
configuration, or one line per reason none does, each saying who refuses: the physics, with a
witness (:func:`_physics_reasons`: a margin no stone allows, a layout no footsteps cross), or
the method, with the default construction's failed conditions: the target's interval, stone
0, the floor, the impact condition (a capture overshoot ``xi_hi > xi_lo`` within
``leg_reach``), the start of every step, the timing window and the geometry of the circles'
rows (:func:`_design_reasons`; the other constructions are checked state by state,
:func:`_joint_infeasible`; see :class:`~safe_envs.stepping_stones.SteppingStonesEnv`,
"Certified Region"). :func:`_terrain_reasons` does the same for a fixed layout against the
declared ranges; :func:`_sample_certified_kwargs`, :func:`_certified_edges` and
:func:`single_parameter_grid` draw and list configurations.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from safe_envs.errors import method_reason, physics_reason
from safe_envs.region_grid import RegionGrid, sweep
from safe_envs.spec import Array
from safe_envs.stepping_stones.barriers import (
    _barrier_values_and_grads,
    _constraint_values_and_grads,
    _rows,
    _u0_interval,
)
from safe_envs.stepping_stones.design import DesignChoice, WalkerDesign, walker_design
from safe_envs.stepping_stones.params import (
    _PAIRS,
    CAPTURE_MARGIN,
    DOMAIN_SLOPE,
    DOMAIN_SMOOTHING,
    NUM_STONES_RANGE,
    PARAMETER_RANGES,
    PROGRESS_FRACTION,
    RATE_FLOOR,
    REAR_CLEARANCE,
    SLOPE_FRACTION,
)
from safe_envs.stepping_stones.terrain import Terrain

__all__ = ["single_parameter_grid"]


# ---------------------------------------------------------------------- the conditions
def _window_slack(d: WalkerDesign) -> tuple[float, float, float]:
    """The least slack of the timing interval, ``min (min(U, V_x) - max(L, 0))`` (m/s), and where.

    On the certified set the late barrier's row asks ``u_x >= L`` and the early barrier's row
    ``u_x <= U``, both linear in ``xi``; so the worst cases lie at the ends of the ``xi``-range
    ``[max(xi_lo, xi_lo + x), E(x)]`` of each foot position ``x``, checked on a grid of ``x``
    (from the outer circle's rear to ``b``) and ``b`` (from ``b_min`` to ``b_max``).
    Returns ``(slack, x, b)``.
    """
    om, vp, dt = d.omega, d.progress, d.dt
    gain = min(d.alpha, 1.0 / dt)
    grow = om * om * math.exp(om * dt)
    b = np.linspace(d.b_min, d.b_max, 48)[:, None]
    x = d.rear - 0.3 + (b + 0.3 - d.rear) * np.linspace(0.0, 1.0, 400)[None, :]
    e = d.deadline(x, b)
    worst = (math.inf, math.nan, math.nan)
    for xi in (np.maximum(d.xi_lo, d.xi_lo + x), e):
        lower = (om * xi - gain * (e - xi) + 0.5 * dt * (grow * xi + RATE_FLOOR)) / (om / vp * e)
        upper = om * xi + gain * (xi - d.xi_lo - x) - 0.5 * dt * RATE_FLOOR
        slack = np.minimum(upper, d.vx) - np.maximum(lower, 0.0)
        slack = np.where(xi <= e, slack, math.inf)
        i = np.unravel_index(int(np.argmin(slack)), slack.shape)
        if slack[i] < worst[0]:
            worst = (float(slack[i]), float(x[i]), float(b[i[0], 0]))
    return worst


def _geometry_points(d: WalkerDesign, a: float, b: float) -> Array:
    """Foot positions ``(N, 2)`` covering the circles' region: a grid and each boundary arc."""
    c1x, c1z, r1 = d.outer_circle(b)
    c2x, c2z, r2 = d.inner_circle(a)
    xs = np.linspace(d.rear - 0.35, b, 64)
    zs = np.linspace(float(d.floor(d.rear - 0.35)) - 0.02, float(c1z + r1), 32)
    grid = np.stack(np.meshgrid(xs, zs), axis=-1).reshape(-1, 2)
    t = np.linspace(0.0, 2.0 * math.pi, 360, endpoint=False)
    fx = np.linspace(d.rear - 0.35, b, 300)
    pts = np.concatenate([
        grid,
        np.stack([c1x + r1 * np.cos(t), c1z + r1 * np.sin(t)], axis=-1),
        np.stack([c2x + r2 * np.cos(t), c2z + r2 * np.sin(t)], axis=-1),
        np.stack([fx, d.floor(fx)], axis=-1),
    ])  # fmt: skip
    # and the same points pulled a little off (the rows' margins bind in thin bands)
    return np.concatenate([pts, pts + [0.0, 2e-3], pts + [0.0, -2e-3], pts + [2e-3, 0.0]])


def _corner_points(d: WalkerDesign, a: float, b: float) -> Array:
    """Foot positions ``(N, 2)`` crowded where the funnel onto the target narrows.

    Along the outer circle's arc up from ``(b, 0)``, the inner circle's arcs up from ``(a, 0)``
    and from ``(0, 0)`` (angles ``1e-5`` to ``0.3`` rad from each), each also 0.1 % of the
    radius inside the set, and over the target itself (``1e-5`` to ``2`` cm above it).
    """
    c1x, c1z, r1 = d.outer_circle(b)
    c2x, c2z, r2 = d.inner_circle(a)
    step = np.geomspace(1e-5, 0.3, 60)
    end1 = math.atan2(-c1z, b - c1x)
    end2 = math.atan2(-c2z, a - c2x)
    arcs = []
    for scale in (1.0, 1.0 - 1e-3):
        arcs.append(np.stack([c1x + scale * r1 * np.cos(end1 + step),
                              c1z + scale * r1 * np.sin(end1 + step)], axis=-1))  # fmt: skip
    for scale in (1.0, 1.0 + 1e-3):
        for angle in (end2 + step, math.pi - end2 - step):
            arcs.append(np.stack([c2x + scale * r2 * np.cos(angle),
                                  c2z + scale * r2 * np.sin(angle)], axis=-1))  # fmt: skip
    over = np.stack(np.meshgrid(np.linspace(a, b, 40), np.geomspace(1e-5, 0.02, 12)), axis=-1)
    return np.concatenate([*arcs, over.reshape(-1, 2)])


def _geometric_rows(
    d: WalkerDesign, sx: Array, sz: Array, a: Array, b: Array
) -> tuple[Array, Array, Array]:
    """The circles' and the floor's values ``(N, 3)`` and rows ``L_g h u >= c``.

    ``L_g h`` of shape ``(N, 3, 2)`` and ``c`` of shape ``(N, 3)`` (their drift is zero), as
    :func:`_rows` builds them.
    """
    half = 0.5 * (b - d.rear)
    r1 = np.sqrt(half * half + d.outer_depth**2)
    dx1, dz1 = sx - 0.5 * (b + d.rear), sz + d.outer_depth
    rho1 = np.hypot(dx1, dz1)
    k = d.inner_ratio
    dx2, dz2 = sx - 0.5 * a, sz + k * a
    rho2 = np.hypot(dx2, dz2)
    values = np.stack([r1 - rho1, rho2 - a * math.sqrt(0.25 + k * k), sz - d.floor(sx)], axis=-1)
    lg = np.empty(values.shape + (2,))
    lg[:, 0, 0], lg[:, 0, 1] = -dx1 / rho1 * d.vx, -dz1 / rho1 * d.vz
    lg[:, 1, 0], lg[:, 1, 1] = dx2 / rho2 * d.vx, dz2 / rho2 * d.vz
    lg[:, 2, 0], lg[:, 2, 1] = -d.floor_slope_at(sx) * d.vx, d.vz
    vmax = math.hypot(d.vx, d.vz)
    gain = min(d.alpha, 1.0 / d.dt)
    c = -np.where(values >= 0.0, gain * values, d.alpha * values) + 0.5 * d.dt * RATE_FLOOR
    c[:, 0] += 0.5 * d.dt * vmax * vmax / np.maximum(rho1 - vmax * d.dt, 1e-9)
    return values, lg, c


def _geometry_infeasible(d: WalkerDesign, fast: bool = False) -> tuple[int, tuple[float, ...]]:
    """Foot positions where the circles' and the floor's rows cannot serve the timing rows.

    At a position ``p`` the timing rows allow ``u_0`` in ``[l, u]`` with ``l <= L_max / V_x``
    (the late barrier's demand at its most) and ``u >= U_min(p) / V_x``, where ``U_min(p) =
    omega max(xi_lo, xi_lo + x) + alpha max(-x, 0)`` (the early barrier's allowance at its
    least, on the certified set ``xi >= max(xi_lo, xi_lo + x)``). The geometric rows with
    ``|u_1| <= 1`` admit an interval ``[g_lo, g_hi]`` of ``u_0`` (:func:`_u0_interval`); it
    meets every such ``[l, u]`` (with ``l <= u``, the window check) when ``g_lo <= min(U_min /
    V_x, L_max / V_x)`` and ``g_hi >= L_max / V_x``. Checked over a grid and the boundary arcs
    of the circles of a grid of target geometries ``(a, b - a)``. Returns the count of failing
    points and one of them as ``(a, w, sx, sz)``; ``fast``: the four extreme geometries first,
    the rest only where those pass (the count then stops at the first failing part).
    """
    geometries = [(a, w) for a in np.linspace(d.a_min, d.a_max, 9) for w in (d.w_lo, d.w_hi)]
    parts = [geometries[:2] + geometries[-2:], geometries[2:-2]] if fast else [geometries]
    for part in parts:
        count, where = _geometry_part(d, part)
        if count:
            return count, where
    return 0, ()


def _geometry_part(
    d: WalkerDesign, geometries: list[tuple[float, float]]
) -> tuple[int, tuple[float, ...]]:
    """:func:`_geometry_infeasible` over the target geometries ``(a, w)`` given."""
    u_top = min(1.0, d.lead_max / d.vx)
    gain = min(d.alpha, 1.0 / d.dt)
    pts = [(_geometry_points(d, a, a + w), a, w) for a, w in geometries]
    xy = np.concatenate([p for p, _, _ in pts])
    a = np.concatenate([np.full(len(p), av) for p, av, _ in pts])
    w = np.concatenate([np.full(len(p), wv) for p, _, wv in pts])
    sx, sz = xy[:, 0], xy[:, 1]
    values, lg, c = _geometric_rows(d, sx, sz, a, a + w)
    t = d.domain_x - sx
    domain = sz + DOMAIN_SLOPE * 0.5 * (t + np.sqrt(t * t + DOMAIN_SMOOTHING**2))
    inside = np.all(values >= 0.0, axis=1) & (domain >= 0.0)
    g_lo, g_hi = _u0_interval(lg[inside], c[inside])
    x_in = sx[inside]
    u_min = d.omega * np.maximum(d.xi_lo, d.xi_lo + x_in) + gain * np.maximum(-x_in, 0.0)
    need_lo = np.minimum(u_min / d.vx, u_top)
    bad = (g_lo > need_lo + 1e-12) | (g_hi < u_top - 1e-12) | (g_lo > g_hi + 1e-12)
    if not bad.any():
        return 0, ()
    i = int(np.argmax(bad))
    where = (float(a[inside][i]), float(w[inside][i]), float(x_in[i]), float(sz[inside][i]))
    return int(bad.sum()), where


def _start_infeasible(d: WalkerDesign) -> tuple[float, tuple[float, ...]]:
    """The least barrier value of a step's start, over landings, heights and next targets.

    After a touch-down at ``x_l`` (in ``[a_min, b_max]``) the trailing foot starts at ``(-x_l,
    dz)``, ``|dz| <= D_f``, for a next target ``(a', w')`` in range: it must lie inside the
    outer circle, outside the inner circle and above the floor. Returns the least value
    (negative: a start outside the set) and where, as ``(x_l, dz, a', w')``.
    """
    xl = np.linspace(d.a_min, d.b_max, 40)
    dz = np.linspace(-d.floor_depth, d.floor_depth, 5)
    ap = np.linspace(d.a_min, d.a_max, 20)
    wp = np.linspace(d.w_lo, d.w_hi, 3)
    grid = np.stack(np.meshgrid(xl, dz, ap, wp, indexing="ij"), axis=-1).reshape(-1, 4)
    x = np.zeros((len(grid), 8))
    x[:, 2], x[:, 3], x[:, 4], x[:, 5] = -grid[:, 0], grid[:, 1], grid[:, 2], grid[:, 3]
    x[:, 0] = 0.2
    values, _ = _barrier_values_and_grads(d, x)
    least = values[:, :3].min(axis=1)
    i = int(np.argmin(least))
    return float(least[i]), tuple(float(v) for v in grid[i])


def _joint_infeasible(d: WalkerDesign, fast: bool = False) -> tuple[int, tuple[float, ...]]:
    """States of the certified set where the filter's own rows admit no action in the box.

    The direct form of the certificate's claim, without the separation of the window and the
    geometry (which asks the geometric rows for ``u_0 = L_max / V_x`` at every position, also
    where no capture point is admissible): at each foot position (below) that lies in the set
    (every barrier and constraint ``>= 0``), and at both ends of the capture point's range
    ``[max(xi_lo, xi_lo + sx), E(sx)]`` there, the five rows of :func:`_rows`, ``0 <= u'_0 <=
    1`` and ``|u'_1| <= 1`` are jointly feasible (Fourier-Motzkin, :func:`_u0_interval`; the
    spec's backup then meets them: the timing rows bound ``u'_0`` alone, so the feasible
    ``u'_0`` are its interval, and at each some ``u'_1``). The rows depend on ``(y, v)`` only
    through ``xi`` (``L_f h`` is ``-+omega xi`` for the capture barriers, ``0`` for the
    others), their ``L_g h`` not at all, and their right-hand sides are affine in ``xi`` on the
    set: the ``xi`` for which they are feasible form an interval, so its ends decide. The
    positions: those of :func:`_geometry_points` and :func:`_corner_points`, for 17 near
    ends by the shortest, the middle and the longest target. Returns the count of infeasible
    states and one as ``(a, w, sx, sz, xi)``; ``fast``: every seventh position of the four
    extreme geometries first.
    """
    widths = (d.w_lo, 0.5 * (d.w_lo + d.w_hi), d.w_hi)
    geometries = [(a, w) for a in np.linspace(d.a_min, d.a_max, 17) for w in widths]
    extremes = [geometries[0], geometries[2], geometries[-3], geometries[-1]]
    parts = [(extremes, 7), (geometries, 1)] if fast else [(geometries, 1)]
    for part, stride in parts:
        for a, w in part:
            count, where = _joint_part(d, a, w, stride)
            if count:
                return count, where
    return 0, ()


def _joint_part(d: WalkerDesign, a: float, w: float, stride: int) -> tuple[int, tuple[float, ...]]:
    """:func:`_joint_infeasible` at one target geometry (every ``stride``-th position)."""
    pts = np.concatenate([_geometry_points(d, a, a + w), _corner_points(d, a, a + w)])[::stride]
    sx, sz = pts[:, 0], pts[:, 1]
    low, high = np.maximum(d.xi_lo, d.xi_lo + sx), d.deadline(sx, a + w)
    keep = low <= high
    xi = np.concatenate([low[keep], high[keep]])
    x = np.zeros((len(xi), 8))
    x[:, 1], x[:, 2], x[:, 3] = d.omega * xi, np.tile(sx[keep], 2), np.tile(sz[keep], 2)
    x[:, 4], x[:, 5], x[:, 6], x[:, 7] = a, w, -d.margin, d.margin
    values, _ = _barrier_values_and_grads(d, x)
    cons, _ = _constraint_values_and_grads(d, x)
    x = x[np.all(values >= 0.0, axis=1) & np.all(cons >= 0.0, axis=1)]
    lg, c = _rows(d, x)
    with np.errstate(divide="ignore", invalid="ignore"):
        lo, hi = _u0_interval(lg, c)
    bad = np.maximum(lo, 0.0) > np.minimum(hi, 1.0) + 1e-12  # u'_0 in [0, 1], as the backup
    if not bad.any():
        return 0, ()
    i = int(np.argmax(bad))
    where = (a, w, float(x[i, 2]), float(x[i, 3]), float(x[i, 1] / d.omega))
    return int(bad.sum()), where


def _named(params: Mapping[str, Any], *names: str) -> str:
    return ", ".join(f"{n}={params[n]!r}" for n in names)


def _basic_reasons(d: WalkerDesign, params: Mapping[str, Any], fast: bool = False) -> list[str]:
    """The design's conditions but the rows' feasibility: its target, start, floor, overshoot.

    One line per failed condition (``fast``: the first only).
    """
    if d.a_min <= 0.0 or d.w_lo <= 0.0:
        return [
            f"the target must start ahead of the stance foot and be non-empty: "
            f"{_named(params, 'gap', 'stone_width', 'foot_margin')} give a_min = "
            f"{d.a_min:.3g} m and targets down to {d.w_lo:.3g} m"
        ]
    reasons = []
    first = float(params["first_stone_width"])
    if first < d.a_min + d.margin:
        reasons.append(
            f"stone 0 (first_stone_width={first!r} m) must hold both feet at the start, the "
            f"trailing foot at least a_min = {d.a_min:.3g} m behind the stance foot and that "
            f"foot_margin = {d.margin:g} m behind the front edge"
        )
    if d.floor_knee > 0.0:
        names = ("stone_height", "gap", "foot_margin", "lift_speed", "swing_speed")
        reasons.append(
            f"stone tops differ by up to 2 stone_height = {d.floor_depth:.3g} m: the floor that "
            f"starts there at the nearest trailing foot (x = -a_min = {-d.a_min:.3g} m) and rises "
            f"at the circles' slope {d.slope:.3g} (= {d.slope * d.lead_max / d.vz:.3g} V_z / "
            f"L_max) reaches the landing plane {d.floor_knee:.3g} m ahead of the stance foot "
            f"({_named(params, *names)}): lower stone_height, widen the shortest gap or raise "
            "lift_speed"
        )
    if reasons and fast:
        return reasons
    if d.xi_hi <= d.xi_lo:
        names = ("stone_width", "gap", "swing_speed", "gravity", "com_height", "dt", "leg_reach")
        return reasons + [
            f"no capture-point overshoot xi_hi above xi_lo = {d.xi_lo} m lets every touch-down "
            f"start the next step in time and keeps the farthest capture point b_max + xi_hi "
            f"(b_max = {d.b_max:.4g} m) within leg_reach (largest {d.xi_hi:.3g} m) for "
            f"{_named(params, *names)}: narrower ranges of gaps and widths, a faster swing, a "
            "taller pendulum or a longer leg are needed"
        ]
    least, at = _start_infeasible(d)
    if least < 0.0:
        reasons.append(
            f"a step can start outside the circles (by {-least:.3g} m at (x_l, dz, a', w') = "
            f"{tuple(round(v, 4) for v in at)} m) for "
            f"{_named(params, 'stone_height', 'stone_width', 'gap', 'foot_margin')}"
        )
    return reasons


def _separation_reasons(
    d: WalkerDesign, params: Mapping[str, Any], fast: bool = False
) -> list[str]:
    """The rows' feasibility by separation: the window and the geometry (``fast``: the first)."""
    reasons = []
    slack, wx, wb = _window_slack(d)
    if slack < 0.0:
        names = ("swing_speed", "gravity", "com_height", "dt", "stone_width", "gap")
        reasons.append(
            f"the capture barriers' timing interval closes by {-slack:.3g} m/s (swing foot at "
            f"x = {wx:.3g} m, far end b = {wb:.3g} m) for {_named(params, *names)}"
        )
        if fast:
            return reasons
    bad, where = _geometry_infeasible(d, fast)
    if bad:
        names = ("swing_speed", "lift_speed", "dt", "stone_height", "stone_width", "gap")
        reasons.append(
            f"the circles' rows admit no vertical swing speed at {bad} checked positions, e.g. "
            f"(a, w, sx, sz) = {tuple(round(v, 4) for v in where)} m, for "
            f"{_named(params, *names)}"
        )
    return reasons


def _design_reasons(d: WalkerDesign, params: Mapping[str, Any]) -> list[str]:
    """One line per condition of the design ``d`` fails, the rows by separation (empty: passes)."""
    reasons = _basic_reasons(d, params)
    if reasons and d.xi_hi <= d.xi_lo:
        return reasons
    return reasons + _separation_reasons(d, params)


def _design_passes(d: WalkerDesign, params: Mapping[str, Any]) -> bool:
    """Whether the design ``d`` certifies: its basic conditions, then its rows state by state.

    (:func:`_basic_reasons`, then :func:`_joint_infeasible`: the separation argument, a
    sufficient condition, is left to the first design's report.)
    """
    return not _basic_reasons(d, params, fast=True) and not _joint_infeasible(d, True)[0]


# ---------------------------------------------------------------------- what the physics forbids
def _physics_reasons(params: Mapping[str, Any]) -> list[str]:
    """One line per witness that no walker keeps the constraints (empty: none found).

    Two witnesses: a stone narrower than ``2 foot_margin`` (no landing keeps the margin), and
    a layout of the declared ranges that no sequence of footsteps can cross
    (:func:`_walk_witness`).
    """
    reasons = []
    (w_min, _), m = params["stone_width"], float(params["foot_margin"])
    if w_min <= 2.0 * m:
        reasons.append(
            physics_reason(
                f"foot_margin={m!r} m asks every footstep to land at least foot_margin inside "
                f"both ends of its stone, and a stone of the narrowest width (stone_width "
                f"starts at {w_min!r} m <= 2 foot_margin) has no such stretch to land on"
            )
        )
    walk = _walk_witness(params)
    if walk:
        reasons.append(physics_reason(walk))
    return reasons


def _walk_witness(params: Mapping[str, Any]) -> str:
    """A layout in the declared ranges no walker crosses, as a sentence (empty: none found).

    The layout: every gap ``g = gap[1]``, every stone ``W = stone_width[1]`` wide, tops level;
    stone ``k >= 1`` starts at ``g + (k - 1)(g + W)`` from stone 0's front edge, where the
    stance foot starts (at or behind it). The constraints hold at every sample: ``xi`` in
    ``[xi_lo, leg_reach]``. So a touch-down at ``x_l`` from the stance foot has ``xi <=
    leg_reach e^{omega dt}`` just before (the last sample is at most ``dt`` earlier) and ``xi -
    x_l >= xi_lo e^{-omega dt}`` just after: ``x_l <= R = leg_reach e^{omega dt} - xi_lo
    e^{-omega dt}``. A step lasts at most ``T = ln(leg_reach / xi_lo) / omega + 2 dt`` (between
    the first sample after a touch-down and the last before the next, ``xi`` grows as ``e^{omega
    t}`` from ``xi_lo`` at least to ``leg_reach`` at most), and its swing carries the trailing
    foot, two stones back, at most ``S = swing_speed T``. So landing ``k`` lies at most ``U_k =
    min(U_{k-1} + R, U_{k-2} + S)`` ahead (``U_0 = 0``, ``U_1 = R``); where ``U_k`` falls short
    of stone ``k``'s start, landing ``k`` cannot be on it (a layout of ``k + 1 <= 10000`` stones,
    as ``stones=`` or ``reset(options=...)`` accepts).
    """
    omega = math.sqrt(float(params["gravity"]) / float(params["com_height"]))
    dt, reach, xi_lo = float(params["dt"]), float(params["leg_reach"]), CAPTURE_MARGIN
    g, width = float(params["gap"][1]), float(params["stone_width"][1])
    stride = reach * math.exp(omega * dt) - xi_lo * math.exp(-omega * dt)
    swing = float(params["swing_speed"]) * (math.log(reach / xi_lo) / omega + 2.0 * dt)
    before, last = 0.0, stride
    for k in range(1, NUM_STONES_RANGE[1]):
        if k > 1:
            before, last = last, min(last + stride, before + swing)
        start = g + (k - 1) * (g + width)
        if last < start:
            return (
                f"on the layout of gaps {g:.4g} m and stones {width:.4g} m wide (the longest of "
                f"gap={params['gap']!r} and stone_width={params['stone_width']!r}), stone {k} "
                f"starts {start:.4g} m ahead of stone 0's front edge and {k} footsteps reach at "
                f"most {last:.4g} m: a footstep is at most leg_reach e^(omega dt) - xi_lo "
                f"e^(-omega dt) = {stride:.4g} m long (the capture point must stay in [xi_lo, "
                f"leg_reach] at every sample) and a swing carries the foot at most swing_speed "
                f"(ln(leg_reach / xi_lo) / omega + 2 dt) = {swing:.4g} m (leg_reach={reach!r}, "
                f"swing_speed={params['swing_speed']!r}, gravity={params['gravity']!r}, "
                f"com_height={params['com_height']!r}, dt={dt!r})"
            )
        if k > 1 and stride >= g + width and swing >= 2.0 * (g + width):
            return ""  # U_k - start_k >= min of the two before, both >= 0: never short
    return ""


# ---------------------------------------------------------------------- the designs tried
#: the shield's speed boxes ``(box_x, box_z)`` tried, in order
_BOXES = ((1.0, 1.0), (0.5, 1.0), (1.0, 0.5), (0.25, 1.0), (1.0, 0.25), (0.5, 0.5))
#: the shapes ``(target_width, progress_fraction, slope_fraction, rear_clearance)`` tried
_SHAPES = (
    (math.inf, PROGRESS_FRACTION, SLOPE_FRACTION, REAR_CLEARANCE),
    (math.inf, PROGRESS_FRACTION, 0.9, REAR_CLEARANCE),
    (math.inf, 0.7, SLOPE_FRACTION, REAR_CLEARANCE),
    (math.inf, 0.55, SLOPE_FRACTION, REAR_CLEARANCE),
    (0.2, PROGRESS_FRACTION, SLOPE_FRACTION, REAR_CLEARANCE),
    (0.2, 0.55, SLOPE_FRACTION, REAR_CLEARANCE),
    (0.1, PROGRESS_FRACTION, SLOPE_FRACTION, REAR_CLEARANCE),
    (0.05, 0.95, SLOPE_FRACTION, REAR_CLEARANCE),
    (0.05, 0.4, SLOPE_FRACTION, REAR_CLEARANCE),
    (math.inf, 0.4, SLOPE_FRACTION, 0.5),
    (0.05, 0.7, SLOPE_FRACTION, 0.5),
    (0.02, PROGRESS_FRACTION, SLOPE_FRACTION, 1.0),
    (0.02, 0.6, 0.8, 2.0),
)
#: every construction the certificate tries, in order; the first is the default
DESIGNS: tuple[DesignChoice, ...] = tuple(
    DesignChoice(bx, bz, *shape) for bx, bz in _BOXES for shape in _SHAPES
)

#: the parameters the region depends on
_KEYS = (
    "gravity", "com_height", "swing_speed", "lift_speed", "stone_width", "gap",
    "stone_height", "foot_margin", "leg_reach", "dt", "first_stone_width",
)  # fmt: skip


def _key(params: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    return tuple((k, tuple(params[k]) if k in _PAIRS else params[k]) for k in _KEYS)


@functools.lru_cache(maxsize=256)
def _first_design_cached(key: tuple[tuple[str, Any], ...]) -> tuple[str, ...]:
    params = dict(key)
    return tuple(_design_reasons(walker_design(params), params))


@functools.lru_cache(maxsize=256)
def _certified_cached(key: tuple[tuple[str, Any], ...]) -> tuple[WalkerDesign, tuple[str, ...]]:
    params = dict(key)
    first = _first_design_cached(key)
    if not first:
        return walker_design(params), ()
    physics = _physics_reasons(params)
    if physics:
        return walker_design(params), tuple(physics)
    for choice in DESIGNS:
        d = walker_design(params, choice)
        if _design_passes(d, params):
            return d, ()
    reasons = [method_reason(r) for r in first]
    reasons.append(
        method_reason(
            f"no construction of the {len(DESIGNS)} the certificate tries (smaller speed boxes, "
            "the walker aiming at the last part of each stone, slower design speeds, steeper "
            "circles) passes, its rows checked state by state as well"
        )
    )
    return walker_design(params), tuple(reasons)


def _certified_design(params: Mapping[str, Any]) -> tuple[WalkerDesign, list[str]]:
    """The first design of :data:`DESIGNS` that certifies ``params``, or why none does.

    Returns ``(design, reasons)``: the certifying design and no reasons, or the first design
    and one line per reason, each saying who refuses (:func:`~safe_envs.errors.physics_reason`
    with its witness, where the physics forbids the configuration; else
    :func:`~safe_envs.errors.method_reason`: the first design's failed conditions).
    """
    d, reasons = _certified_cached(_key(params))
    return d, list(reasons)


def _region_reasons(params: Mapping[str, Any]) -> list[str]:
    """One line per reason the configuration is not certified (empty: certified)."""
    return _certified_design(params)[1]


# ---------------------------------------------------------------------- a fixed layout
def _terrain_reasons(terrain: Terrain, params: Mapping[str, Any]) -> list[str]:
    """One line per stone of a fixed layout outside the declared ranges (of checked ``params``).

    Each a :func:`~safe_envs.errors.method_reason`: the certificate covers the declared ranges.
    """
    reasons = []
    stone_width, gap, h = params["stone_width"], params["gap"], params["stone_height"]
    (w_lo, w_hi), (g_lo, g_hi), first_width = stone_width, gap, params["first_stone_width"]
    widths = terrain.ends - terrain.starts
    gaps = terrain.starts[1:] - terrain.ends[:-1]
    tol = 1e-9
    if widths[0] < first_width - tol:
        reasons.append(
            f"stones[0] is {widths[0]:.4g} m wide; the start stone must be at least "
            f"first_stone_width={first_width!r} m"
        )
    if abs(terrain.heights[0]) > h + tol:
        reasons.append(
            f"stones[0] has its top at {terrain.heights[0]:.4g} m, outside "
            f"[-stone_height, stone_height] = [{-h:g}, {h:g}] m"
        )
    for i in range(1, len(terrain)):
        if not (w_lo - tol <= widths[i] <= w_hi + tol):
            reasons.append(
                f"stones[{i}] is {widths[i]:.4g} m wide, outside stone_width={stone_width}"
            )
        if not (g_lo - tol <= gaps[i - 1] <= g_hi + tol):
            reasons.append(f"the gap before stones[{i}] is {gaps[i - 1]:.4g} m, outside gap={gap}")
        if abs(terrain.heights[i]) > h + tol:
            reasons.append(
                f"stones[{i}] has its top at {terrain.heights[i]:.4g} m, outside "
                f"[-stone_height, stone_height] = [{-h:g}, {h:g}] m"
            )
    return [method_reason(r) for r in reasons]


# ---------------------------------------------------------------------- samples
def _sample_certified_kwargs(
    rng: np.random.Generator, defaults: Mapping[str, Any]
) -> dict[str, Any]:
    """``gym.make`` kwargs drawn across the certified region (the env's ``defaults`` fill the rest).

    The pendulum (``gravity``, ``com_height``), the swing speeds, the terrain's ranges
    (gaps, widths, heights, margin) and ``dt`` vary, each at an end of its draw range with
    probability 0.1 apiece; draws the first construction of :data:`DESIGNS` does not certify
    are drawn again (the draws stay where the default construction holds). ``leg_reach`` is
    set to the certified minimum plus ``U(0, 0.3)`` m.
    """
    for _ in range(10_000):

        def pick(low: float, high: float) -> float:
            r = rng.random()
            return low if r < 0.1 else high if r < 0.2 else float(rng.uniform(low, high))

        g_lo = pick(0.1, 0.3)
        w_lo = pick(0.15, 0.35)
        kwargs: dict[str, Any] = {
            "gravity": pick(7.0, 12.0),
            "com_height": pick(0.7, 1.3),
            "swing_speed": pick(5.0, 8.0),
            "lift_speed": pick(3.0, 6.0),
            "stone_width": (w_lo, w_lo + pick(0.0, 0.15)),
            "gap": (g_lo, g_lo + pick(0.0, 0.2)),
            "stone_height": pick(0.0, 0.03),
            "foot_margin": pick(0.01, 0.03),
            "dt": pick(0.005, 0.02),
            "num_stones": int(rng.integers(8, 25)),
        }
        params = {**defaults, **kwargs}
        d = walker_design({**params, "leg_reach": math.inf})  # xi_hi as the impact allows
        params["leg_reach"] = kwargs["leg_reach"] = float(
            min(PARAMETER_RANGES["leg_reach"][1], d.b_max + d.xi_hi + rng.uniform(0.0, 0.3))
        )
        if not _first_design_cached(_key(params)):
            return kwargs
    raise RuntimeError("no certified configuration found")  # pragma: no cover


def _certified_edges() -> list[dict[str, Any]]:
    """Configurations at the region's edges (each checked certified).

    The defaults, flat terrain with short gaps, the tallest steps, the widest gap and width
    ranges, a fine control period (the default 0.02 s is the longest certified), a short
    fast pendulum, slow feet, low and high gravity, a tall pendulum.
    """
    return [
        {},
        {"stone_height": 0.0, "gap": (0.1, 0.3)},
        {"stone_height": 0.03, "gap": (0.2, 0.3)},
        {"gap": (0.15, 0.4)},
        {"stone_width": (0.15, 0.35)},
        {"dt": 0.005},
        {"com_height": 0.8, "swing_speed": 7.0},
        {"swing_speed": 4.5, "lift_speed": 2.5},
        {"gravity": 20.0},
        {"gravity": 3.7, "leg_reach": 1.5},
        {"com_height": 2.0, "leg_reach": 1.5},
    ]


# ---------------------------------------------------------------------- the region's map
def _seven(low: float, high: float) -> list[float]:
    """Seven values across ``[low, high]``: geometric where ``low > 0`` and ``high >= 10 low``."""
    if low > 0.0 and high >= 10.0 * low:
        return [float(v) for v in np.geomspace(low, high, 7)]
    return [float(v) for v in np.linspace(low, high, 7)]


def single_parameter_grid() -> list[dict[str, Any]]:
    """``gym.make`` kwargs, each varying one parameter from the defaults across its range.

    Seven values per parameter of the Arguments table with a range (those of
    :data:`~safe_envs.stepping_stones.params.PARAMETER_RANGES` in its order, then
    ``num_stones``): evenly spaced, or evenly spaced in the logarithm where the range spans a
    factor of 10 or more from a positive end (``gravity``, ``com_height``, the speeds,
    ``first_stone_width``, ``leg_reach``, ``desired_speed``, ``dt``, ``num_stones``, the
    last rounded to integers). A ``(low, high)`` pair (``stone_width``, ``gap``) takes the
    range cut into seven equal windows, ``(e_i, e_{i+1})`` of ``e = linspace(low, high, 8)``.
    Each dict holds the one varied parameter; the defaults fill the rest.
    """
    out: list[dict[str, Any]] = []
    for name, (low, high, _) in PARAMETER_RANGES.items():
        if name in _PAIRS:
            ends = [float(v) for v in np.linspace(low, high, 8)]
            out += [{name: (ends[i], ends[i + 1])} for i in range(7)]
        else:
            out += [{name: v} for v in _seven(low, high)]
    out += [{"num_stones": round(v)} for v in _seven(*NUM_STONES_RANGE)]
    return out


def map_grid() -> RegionGrid:
    """The grid ``python -m eval.region_map`` maps SteppingStones' certified region on.

    One sweep from the defaults: the points of :func:`single_parameter_grid`, grouped by
    the parameter each varies.
    """
    values: dict[str, list[Any]] = {}
    for kwargs in single_parameter_grid():
        ((name, value),) = kwargs.items()
        values.setdefault(name, []).append(value)
    return RegionGrid((sweep("from the defaults", values),))
