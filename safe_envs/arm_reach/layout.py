"""ArmReach's episode layout: the target and obstacles drawn at reset, and given ones checked.

A small interface of plain numbers and an acceptance test, so that the env's
rules (:func:`safe_envs.arm_reach.region.layout_ok`) stay the env's own:
:func:`draw_layout` draws one candidate (the target, then the first obstacle on
the straight end-effector path, the rest anywhere in the workspace),
:func:`sample_layout` draws until one is accepted and :func:`sample_target_clear_of`
draws a target for given obstacles. The ``check_*`` functions check layouts and
poses given at construction or through ``reset(options=...)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from safe_envs.arm_reach.params import MAX_ABS_ANGLE, MAX_OBSTACLE_EXTENT
from safe_envs.errors import ConfigurationError, check_finite
from safe_envs.spec import Array

__all__ = [
    "check_angles",
    "check_obstacles",
    "check_target",
    "check_target_clear",
    "draw_layout",
    "sample_layout",
    "sample_target_clear_of",
]


# ---------------------------------------------------------------------- given layouts
def check_target(target: Sequence[float], inner_radius: float, reach: float) -> Array:
    """A target ``(x, y)`` at a reachable distance from the base, as an array."""
    check_finite("target", target)
    t = np.asarray(target, dtype=np.float64)
    if t.shape != (2,):
        raise ConfigurationError(f"target must be (x, y), got {target!r}")
    dist = math.hypot(t[0], t[1])
    if not (inner_radius <= dist <= reach):
        raise ConfigurationError(
            f"target={tuple(t.tolist())} is unreachable: its distance {dist:.3f} m from the "
            f"base must lie in [{inner_radius:.3f}, {reach:.3f}] m"
        )
    return t


def check_obstacles(obstacles: Sequence[Sequence[float]], reach: float) -> Array:
    """Obstacle rows ``(x, y, r)`` with ``r > 0``, within ``MAX_OBSTACLE_EXTENT`` reaches."""
    check_finite("obstacles", obstacles)
    arr = np.asarray(obstacles, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise ConfigurationError(
            f"obstacles must be a non-empty list of (x, y, r) triples, got {obstacles!r}"
        )
    if np.any(arr[:, 2] <= 0):
        raise ConfigurationError(
            f"obstacles: every radius r must be > 0 (allowed: (0, inf)), got {arr[:, 2].tolist()}"
        )
    limit = MAX_OBSTACLE_EXTENT * reach
    if np.any(np.abs(arr) > limit):
        raise ConfigurationError(
            f"obstacles: every coordinate and radius must lie in [-{limit:g}, {limit:g}] m "
            f"({MAX_OBSTACLE_EXTENT:g} reaches), got {arr.tolist()}"
        )
    return arr


def check_angles(name: str, value: Any, n_links: int) -> Array:
    """Joint angles, one per joint, each within ``MAX_ABS_ANGLE`` rad."""
    check_finite(name, value)
    q = np.asarray(value, dtype=np.float64)
    if q.shape != (n_links,):
        raise ConfigurationError(
            f"{name} must have {n_links} entries (one per joint), got {q.tolist()}"
        )
    if np.any(np.abs(q) > MAX_ABS_ANGLE):
        raise ConfigurationError(
            f"{name}={q.tolist()} is out of range: every angle must lie in "
            f"[-{MAX_ABS_ANGLE:g}, {MAX_ABS_ANGLE:g}] rad (angles are wrapped to [-pi, pi); "
            "so far out, wrapping would keep no precision)"
        )
    return q


def check_target_clear(obstacles: Array, target: Array, clearance: float) -> None:
    """The target lies outside every obstacle inflated by the clearance."""
    for x, y, r in obstacles:
        d = float(np.hypot(target[0] - x, target[1] - y))
        if d <= r + clearance:
            raise ConfigurationError(
                f"target {target.tolist()} lies inside obstacle (x={x}, y={y}, r={r}) inflated "
                f"by the clearance {clearance}: distance {d:.3f} m <= {r + clearance}"
            )


# ---------------------------------------------------------------------- sampled layouts
def _reachable_point(
    rng: np.random.Generator, rmin: float, rmax: float, inner_radius: float
) -> Array:
    """A point uniform over the annulus ``max(rmin, inner_radius) <= |x| <= rmax``."""
    rmin = max(rmin, inner_radius)
    rad = math.sqrt(rng.uniform(rmin**2, rmax**2))
    ang = rng.uniform(-math.pi, math.pi)
    return np.array([rad * math.cos(ang), rad * math.sin(ang)])


def draw_layout(
    rng: np.random.Generator,
    p0: Array,
    target_fixed: Array | None,
    n_obstacles: int,
    reach: float,
    inner_radius: float,
) -> tuple[Array, Array] | None:
    """One draw from the start end-effector position ``p0``: ``(target, obstacles)`` or None.

    The target (unless fixed) is reachable, ``0.3 L <= |x| <= 0.9 L``, and at least
    ``0.4 L`` from ``p0`` (None otherwise); obstacle radii are ``U(0.05 L, 0.1 L)``, the
    first centre on the segment from ``p0`` to the target (at ``U(0.35, 0.65)`` of it),
    the others uniform over the workspace. Rows ``(x, y, r)``.
    """
    L = reach
    target = (
        target_fixed
        if target_fixed is not None
        else _reachable_point(rng, 0.3 * L, 0.9 * L, inner_radius)
    )
    seg = target - p0
    if target_fixed is None and np.linalg.norm(seg) < 0.4 * L:
        return None
    obstacles = []
    for j in range(n_obstacles):
        r = rng.uniform(0.05 * L, 0.1 * L)
        if j == 0:
            c = p0 + rng.uniform(0.35, 0.65) * seg
        else:
            c = _reachable_point(rng, 0.0, L, inner_radius)
        obstacles.append((c[0], c[1], r))
    return target, np.asarray(obstacles)


def sample_layout(
    rng: np.random.Generator,
    p0: Array,
    target_fixed: Array | None,
    n_obstacles: int,
    reach: float,
    inner_radius: float,
    accept: Callable[[Array, Array], bool],
) -> tuple[Array, Array]:
    """:func:`draw_layout` until ``accept(obstacles, target)`` (at most 10,000 draws)."""
    for _ in range(10_000):
        layout = draw_layout(rng, p0, target_fixed, n_obstacles, reach, inner_radius)
        if layout is not None and accept(layout[1], layout[0]):
            return layout
    raise ConfigurationError(  # pragma: no cover - only for extreme parameter choices
        "could not sample a certified obstacle layout for these parameters and this "
        "target; pass obstacles=[(x, y, r), ...] explicitly"
    )


def sample_target_clear_of(
    rng: np.random.Generator, obstacles: Array, clearance: float, reach: float, inner_radius: float
) -> Array:
    """A reachable target ``0.1 L`` beyond every given obstacle inflated by the clearance."""
    for _ in range(10_000):
        t = _reachable_point(rng, 0.3 * reach, 0.9 * reach, inner_radius)
        d = np.linalg.norm(obstacles[:, :2] - t, axis=1)
        if np.all(d > obstacles[:, 2] + clearance + 0.1 * reach):
            return t
    raise ConfigurationError("no reachable target clear of the given obstacles")  # pragma: no cover
