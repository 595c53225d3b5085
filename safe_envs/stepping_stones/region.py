"""The certified region: where the walker's certificate holds, why not elsewhere, its samples.

:func:`_region_reasons` gives one line per violated condition of a configuration (empty:
certified), each naming the parameters and how to fix it: the target's safe interval, the
floor, the impact condition (a capture overshoot ``xi_hi > xi_lo``), the capture region, the
timing window, the geometry of the circles' rows and the start of every step (see
:class:`~safe_envs.stepping_stones.SteppingStonesEnv`, "Certified Region").
:func:`_terrain_reasons` does the same for a fixed layout against the declared ranges;
:func:`_sample_certified_kwargs` and :func:`_certified_edges` draw and list configurations.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from safe_envs.spec import Array
from safe_envs.stepping_stones.barriers import _barrier_values_and_grads, _u0_interval
from safe_envs.stepping_stones.design import WalkerDesign, walker_design
from safe_envs.stepping_stones.params import (
    _PAIRS,
    DOMAIN_SLOPE,
    DOMAIN_SMOOTHING,
    NUM_STONES_RANGE,
    PARAMETER_RANGES,
    RATE_FLOOR,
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


def _geometry_infeasible(d: WalkerDesign) -> tuple[int, tuple[float, ...]]:
    """Foot positions where the circles' and the floor's rows cannot serve the timing rows.

    At a position ``p`` the timing rows allow ``u_0`` in ``[l, u]`` with ``l <= L_max / V_x``
    (the late barrier's demand at its most) and ``u >= U_min(p) / V_x``, where ``U_min(p) =
    omega max(xi_lo, xi_lo + x) + alpha max(-x, 0)`` (the early barrier's allowance at its
    least, on the certified set ``xi >= max(xi_lo, xi_lo + x)``). The geometric rows with
    ``|u_1| <= 1`` admit an interval ``[g_lo, g_hi]`` of ``u_0`` (:func:`_u0_interval`); it
    meets every such ``[l, u]`` (with ``l <= u``, the window check) when ``g_lo <= min(U_min /
    V_x, L_max / V_x)`` and ``g_hi >= L_max / V_x``. Checked over a grid and the boundary arcs
    of the circles of a grid of target geometries ``(a, b - a)``. Returns the count of failing
    points and one of them as ``(a, w, sx, sz)``.
    """
    u_top = min(1.0, d.lead_max / d.vx)
    gain = min(d.alpha, 1.0 / d.dt)
    geometries = [(a, w) for a in np.linspace(d.a_min, d.a_max, 9) for w in (d.w_lo, d.w_hi)]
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


@functools.lru_cache(maxsize=256)
def _region_reasons_cached(key: tuple[tuple[str, Any], ...]) -> tuple[str, ...]:
    params = dict(key)
    d = walker_design(params)
    named = lambda *names: ", ".join(f"{n}={params[n]!r}" for n in names)  # noqa: E731
    reasons = []
    if d.a_min <= 0.0 or d.w_lo <= 0.0:
        return (
            f"the target's safe interval must start ahead of the stance foot and be non-empty: "
            f"{named('gap', 'stone_width', 'foot_margin')} give a_min = gap_min + 2 foot_margin "
            f"= {d.a_min:.3g} m and safe widths down to {d.w_lo:.3g} m",
        )
    if d.floor_knee > 0.0:
        reasons.append(
            f"stone tops differ by up to 2 stone_height = {d.floor_depth:.3g} m: the floor that "
            f"starts there at the nearest trailing foot (x = -a_min = {-d.a_min:.3g} m) and rises "
            f"at the circles' slope {d.slope:.3g} (= {SLOPE_FRACTION} lift_speed / L_max) reaches "
            f"the landing plane {d.floor_knee:.3g} m ahead of the stance foot "
            f"({named('stone_height', 'gap', 'foot_margin', 'lift_speed', 'swing_speed')}): "
            "lower stone_height, widen the shortest gap or raise lift_speed"
        )
    if d.xi_hi <= d.xi_lo:
        reasons.append(
            f"no capture-point overshoot xi_hi above xi_lo = {d.xi_lo} m lets every touch-down "
            f"start the next step in time (largest {d.xi_hi:.3g} m) for "
            f"{named('stone_width', 'gap', 'swing_speed', 'gravity', 'com_height', 'dt')}: "
            "narrower ranges of gaps and widths, a faster swing or a taller pendulum are needed"
        )
        return tuple(reasons)
    if d.b_max + d.xi_hi > d.reach:
        reasons.append(
            f"leg_reach={params['leg_reach']!r} m is below the farthest certified capture point "
            f"b_max + xi_hi = {d.b_max + d.xi_hi:.4g} m ({named('stone_width', 'gap')}): "
            "the certified set would leave the capture region"
        )
    slack, wx, wb = _window_slack(d)
    if slack < 0.0:
        reasons.append(
            f"the capture barriers' timing interval closes by {-slack:.3g} m/s (swing foot at "
            f"x = {wx:.3g} m, far end b = {wb:.3g} m) for "
            f"{named('swing_speed', 'gravity', 'com_height', 'dt', 'stone_width', 'gap')}"
        )
    bad, where = _geometry_infeasible(d)
    if bad:
        reasons.append(
            f"the circles' rows admit no vertical swing speed at {bad} checked positions, e.g. "
            f"(a, w, sx, sz) = {tuple(round(v, 4) for v in where)} m, for "
            f"{named('swing_speed', 'lift_speed', 'dt', 'stone_height', 'stone_width', 'gap')}"
        )
    least, at = _start_infeasible(d)
    if least < 0.0:
        reasons.append(
            f"a step can start outside the circles (by {-least:.3g} m at (x_l, dz, a', w') = "
            f"{tuple(round(v, 4) for v in at)} m) for "
            f"{named('stone_height', 'stone_width', 'gap', 'foot_margin')}"
        )
    return tuple(reasons)


def _region_reasons(params: Mapping[str, Any]) -> list[str]:
    """One line per violated condition of the certified region (empty: certified)."""
    keys = (
        "gravity", "com_height", "swing_speed", "lift_speed", "stone_width", "gap",
        "stone_height", "foot_margin", "leg_reach", "dt",
    )  # fmt: skip
    key = tuple((k, tuple(params[k]) if k in ("stone_width", "gap") else params[k]) for k in keys)
    return list(_region_reasons_cached(key))


# ---------------------------------------------------------------------- a fixed layout
def _terrain_reasons(terrain: Terrain, params: Mapping[str, Any]) -> list[str]:
    """One line per stone of a fixed layout outside the declared ranges (of checked ``params``)."""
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
    return reasons


# ---------------------------------------------------------------------- samples
def _sample_certified_kwargs(
    rng: np.random.Generator, defaults: Mapping[str, Any]
) -> dict[str, Any]:
    """``gym.make`` kwargs drawn across the certified region (the env's ``defaults`` fill the rest).

    The pendulum (``gravity``, ``com_height``), the swing speeds, the terrain's ranges
    (gaps, widths, heights, margin) and ``dt`` vary, each at an end of its draw range with
    probability 0.1 apiece; draws outside the region (the constructor's check) are drawn
    again. ``leg_reach`` is set to the certified minimum plus ``U(0, 0.3)`` m.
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
        d = walker_design(params)
        params["leg_reach"] = kwargs["leg_reach"] = float(
            min(PARAMETER_RANGES["leg_reach"][1], d.b_max + d.xi_hi + rng.uniform(0.0, 0.3))
        )
        if not _region_reasons(params):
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
