"""The stones and the swing foot's contact with them.

A :class:`Terrain` is a row of stones in the world frame; the walker sees it relative to its
stance foot (the target's safe interval ``(a, w)`` and the stance stone's ends ``sigma``, the
state's last four entries). Here: layouts drawn, given and extended; the walker's coordinates
on them and its start on stone 0; the touch-down guard of the hybrid model
(:func:`first_contact`, and row by row for the vector env) and the impact map.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from safe_envs.errors import ConfigurationError, check_finite
from safe_envs.spec import Array
from safe_envs.stepping_stones.design import WalkerDesign
from safe_envs.stepping_stones.params import NUM_STONES_RANGE

__all__ = ["Terrain", "first_contact"]


# ---------------------------------------------------------------------- the layout
@dataclass(frozen=True)
class Terrain:
    """A row of stepping stones (m, world frame; stone 0 is where the walker starts).

    Stone ``i`` spans ``[starts[i], ends[i]]`` with its top at ``heights[i]``.
    """

    starts: Array
    ends: Array
    heights: Array

    def __len__(self) -> int:
        return len(self.starts)

    def rows(self) -> list[tuple[float, float, float]]:
        """``[(start, end, height), ...]``."""
        return [
            (float(a), float(b), float(h))
            for a, b, h in zip(self.starts, self.ends, self.heights, strict=True)
        ]


def _terrain_from(stones: Any) -> Terrain:
    """A :class:`Terrain` from rows ``(start, end, height)``, refused unless well formed."""
    check_finite("stones", stones)
    arr = np.asarray(stones, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < NUM_STONES_RANGE[0]:
        raise ConfigurationError(
            f"stones must be rows (start, end, height) of at least {NUM_STONES_RANGE[0]} stones "
            f"(the first is where the walker starts), got shape {arr.shape}"
        )
    if arr.shape[0] > NUM_STONES_RANGE[1]:
        raise ConfigurationError(
            f"stones has {arr.shape[0]} rows; at most {NUM_STONES_RANGE[1]} are accepted"
        )
    bad = np.flatnonzero(arr[:, 1] <= arr[:, 0])
    if bad.size:
        i = int(bad[0])
        raise ConfigurationError(
            f"stones[{i}] = {tuple(arr[i])}: its end must lie beyond its start"
        )
    gaps = arr[1:, 0] - arr[:-1, 1]
    bad = np.flatnonzero(gaps <= 0)
    if bad.size:
        i = int(bad[0])
        raise ConfigurationError(
            f"stones[{i + 1}] starts at {arr[i + 1, 0]!r}, not beyond the end {arr[i, 1]!r} of "
            f"stones[{i}]: stones must be ordered and separated by gaps"
        )
    return Terrain(arr[:, 0].copy(), arr[:, 1].copy(), arr[:, 2].copy())


def _sample_terrain(
    params: Mapping[str, Any], num_stones: int, rng: np.random.Generator
) -> Terrain:
    """``num_stones`` stones drawn in the declared ranges (stone 0 first), plus one more.

    ``params`` are the checked parameters (``first_stone_width``, ``stone_width``, ``gap``,
    ``stone_height``).
    """
    n = num_stones + 1  # one more: the target of the final stance (never stepped on)
    starts, ends, heights = np.empty(n), np.empty(n), np.empty(n)
    starts[0], ends[0], heights[0] = -params["first_stone_width"], 0.0, 0.0
    (w_lo, w_hi), (g_lo, g_hi), h = params["stone_width"], params["gap"], params["stone_height"]
    for i in range(1, n):
        starts[i] = ends[i - 1] + rng.uniform(g_lo, g_hi)
        ends[i] = starts[i] + rng.uniform(w_lo, w_hi)
        heights[i] = rng.uniform(-h, h)
    return Terrain(starts, ends, heights)


def _extend(terrain: Terrain, params: Mapping[str, Any]) -> Terrain:
    """A fixed layout plus a virtual stone after its last (the final stance's target)."""
    (w_lo, _), (g_lo, _) = params["stone_width"], params["gap"]
    start = terrain.ends[-1] + g_lo
    return Terrain(
        np.append(terrain.starts, start),
        np.append(terrain.ends, start + w_lo),
        np.append(terrain.heights, 0.0),
    )


# ---------------------------------------------------------------------- the walker on the stones
def _relative_terrain(
    terrain: Terrain, k: int, p: float, margin: float, target_width: float = math.inf
) -> tuple[float, float, float, float]:
    """``(a, w, sigma_lo, sigma_hi)`` for the stance foot at ``p`` on stone ``k``.

    ``(a, a + w)`` is the target: the next stone's safe interval (the stone less ``margin`` at
    each end), or its last ``target_width`` where the interval is longer.
    """
    tr, m = terrain, margin
    a = tr.starts[k + 1] + m - p
    w = tr.ends[k + 1] - tr.starts[k + 1] - 2.0 * m
    if w > target_width:
        a, w = a + (w - target_width), target_width
    return float(a), float(w), float(tr.starts[k] - p), float(tr.ends[k] - p)


def _stance_range(terrain: Terrain, d: WalkerDesign) -> tuple[float, float]:
    """Where the stance foot may start on stone 0 (world x): the design's stance positions.

    At most ``w_hi`` behind the safe interval's front end (as every later stance foot lies in
    its target) and at least ``a_min`` ahead of the stone's rear end (the trailing foot stands
    at least ``a_min`` behind it, on the stone). Empty (``low > high``) on a stone 0 shorter
    than ``a_min + foot_margin``.
    """
    tr, m = terrain, d.margin
    return max(tr.starts[0] + m, tr.ends[0] - m - d.w_hi, tr.starts[0] + d.a_min), tr.ends[0] - m


def _draw_stance(
    terrain: Terrain, margin: float, width_max: float, rng: np.random.Generator, d: WalkerDesign
) -> float:
    """The stance foot on stone 0: ``U(m, w_max - m)`` behind its front edge, within the stone.

    The draw's far end is cut to :func:`_stance_range` where that is shorter.
    """
    tr, m = terrain, margin
    high = max(m, min(width_max, tr.ends[0] - tr.starts[0]) - m)
    limit = tr.ends[0] - _stance_range(tr, d)[0]
    if limit < high - 1e-12:
        high = max(m, limit)  # (an empty range, uncertified: the stance foot at the front end)
    return float(tr.ends[0] - rng.uniform(m, high))


def _draw_start(
    d: WalkerDesign,
    terrain: Terrain,
    p: float,
    target: tuple[float, float, float, float],
    rng: np.random.Generator,
) -> Array:
    """The walker's start for the stance foot at ``p`` on stone 0 (the env's "Starting State").

    The trailing foot ``U(a_min, b_max)`` behind (within the stone; nearer only where stone 0
    is too short, outside the certified region), at stone 0's height over
    stone 1's; ``y ~ U(-0.1, 0.05)`` m; ``xi = xi_lo + U(0.3, 0.8) (E(sx) - xi_lo)``.
    ``target`` is :func:`_relative_terrain` at ``p``.
    """
    tr = terrain
    a, w, s_lo, s_hi = target
    room = min(d.b_max, p - tr.starts[0])
    back = rng.uniform(min(d.a_min, room), room)  # (closer than a_min only on a short stone 0)
    sx = -back
    sz = float(tr.heights[0] - tr.heights[1])
    xi = d.xi_lo + rng.uniform(0.3, 0.8) * (float(d.deadline(sx, a + w)) - d.xi_lo)
    y = rng.uniform(-0.1, 0.05)
    return np.array([y, d.omega * (xi - y), sx, sz, a, w, s_lo, s_hi])


def _swing_world(terrain: Terrain, k: int, p: float, x: Array) -> tuple[float, float]:
    """The swing foot in the world frame (x, height), stance foot at ``p`` on stone ``k``."""
    top = terrain.heights[min(k + 1, len(terrain) - 1)]
    return float(p + x[2]), float(top + x[3])


def _world_circles(d: WalkerDesign, terrain: Terrain, k: int, p: float, x: Array) -> dict[str, Any]:
    """The step's Figure 9.5 geometry in the world frame (m): both circles, the interval.

    ``{"outer": (cx, cz, r), "inner": (cx, cz, r), "safe_interval": (x_a, x_b, height),
    "stance": (p, height), "floor": [(x, z), ...]}`` (the floor from the outer circle's
    rear to the safe interval's far end), for the stance foot at ``p`` on stone ``k``.
    """
    tr = terrain
    a, w = x[4], x[5]
    top = float(tr.heights[min(k + 1, len(tr) - 1)])
    c1x, c1z, r1 = d.outer_circle(a + w)
    c2x, c2z, r2 = d.inner_circle(a)
    xs = np.linspace(d.rear, a + w, 200)
    return {
        "outer": (float(p + c1x), float(top + c1z), float(r1)),
        "inner": (float(p + c2x), float(top + c2z), float(r2)),
        "safe_interval": (float(p + a), float(p + a + w), top),
        "stance": (float(p), float(tr.heights[k])),
        "floor": [(float(p + fx), float(top + fz)) for fx, fz in zip(xs, d.floor(xs), strict=True)],
    }


# ---------------------------------------------------------------------- the hybrid step
def first_contact(sx: float, sz: float, ux: float, uz: float, duration: float) -> float | None:
    """When the swing foot's straight path ``s + u t`` first enters ``{x > 0, z <= 0}``.

    The guard of the hybrid model: the foot touches the landing plane ahead of the stance foot
    (through its top, ``z = 0`` while descending, or through its side ``x = 0`` below it: a
    stumble). Returns the time in ``[0, duration]``, or ``None`` if the path stays out.
    """
    # t in I_x = {x(t) > 0} and I_z = {z(t) <= 0}, both intervals of [0, duration]
    if sx > 0.0:
        x_lo, x_hi = 0.0, (-sx / ux if ux < 0.0 else math.inf)
    elif ux > 0.0:
        x_lo, x_hi = -sx / ux, math.inf
    else:
        return None
    if sz <= 0.0:
        z_lo, z_hi = 0.0, (-sz / uz if uz > 0.0 else math.inf)
    elif uz < 0.0:
        z_lo, z_hi = sz / -uz, math.inf
    else:
        return None
    t = max(x_lo, z_lo)
    if t > duration or t > min(x_hi, z_hi) or (t == x_hi and sx > 0.0):
        return None
    return t


def _first_contacts(sx: Array, sz: Array, ux: Array, uz: Array, duration: float) -> Array:
    """:func:`first_contact` for arrays: the touch-down times, ``NaN`` where the path stays out.

    The same comparisons and divisions, row by row (a test compares them on random and edge
    cases: a foot on the plane, zero speeds, the side face).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        ahead, down = sx > 0.0, sz <= 0.0
        x_lo = np.where(ahead, 0.0, -sx / ux)
        x_hi = np.where(ahead & (ux < 0.0), -sx / ux, math.inf)
        z_lo = np.where(down, 0.0, sz / -uz)
        z_hi = np.where(down & (uz > 0.0), -sz / uz, math.inf)
        t = np.where(z_lo > x_lo, z_lo, x_lo)  # max(x_lo, z_lo), as Python's max picks
        enters = (ahead | (ux > 0.0)) & (down | (uz < 0.0))
        out = ~((t > duration) | (t > np.minimum(x_hi, z_hi)) | ((t == x_hi) & ahead))
        return np.where(enters & out, t, math.nan)


def _impact(
    terrain: Terrain,
    k: int,
    p: float,
    x: Array,
    y: float,
    v: float,
    x_land: float,
    margin: float,
    target_width: float = math.inf,
) -> tuple[Array, float, dict[str, Any]]:
    """The impact map: the landing point ``x_land`` (from the stance foot) becomes the stance foot.

    Before the touch-down the stance foot is at ``p`` on stone ``k`` and the state ``x`` (its
    torso ``y, v`` at the touch-down given apart). Returns the state after (the torso relative to
    the new stance foot, the trailing foot as the swing foot, the next target and stance stone),
    the new stance foot's world ``x`` and the events ``landed``, ``landing`` (world x),
    ``missed`` (off the target: a stumble lands at ``x_land <= 0``) and ``stumbled``.
    """
    tr = terrain
    target = k + 1
    p_new = p + x_land
    on_stone = bool(tr.starts[target] <= p_new <= tr.ends[target]) and x_land > 0.0
    if target + 1 < len(tr):
        a, w, s_lo, s_hi = _relative_terrain(tr, target, p_new, margin, target_width)
        next_height = tr.heights[target + 1]
    else:  # (a miss onto the virtual stone: the episode ends anyway)
        a, w, s_lo, s_hi = (
            x[4],
            x[5],
            tr.starts[target] - p_new,
            tr.ends[target] - p_new,
        )
        next_height = tr.heights[target]
    # the trailing foot: the old stance foot, on its stone, relative to the new target's top
    after = np.array([y - x_land, v, -x_land, tr.heights[k] - next_height, a, w, s_lo, s_hi])
    events = {
        "landed": True,
        "landing": float(p_new),
        "missed": not on_stone,
        "stumbled": bool(x_land <= 0.0),
    }
    return after, p_new, events
