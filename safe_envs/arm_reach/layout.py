"""ArmReach's given layouts: the target, obstacles and poses passed in, checked.

The ``check_*`` functions check what is given at construction or through
``reset(options=...)``; the layouts drawn at reset come from
:mod:`safe_envs.arms.layout`, under the env's acceptance test
(:func:`safe_envs.arm_reach.region.layout_ok`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
