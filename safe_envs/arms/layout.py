"""The layout both arm envs sample at reset: a target and obstacles across its path.

One draw (:func:`draw_layout`) from the start end-effector position ``p0``: the
target (unless fixed) uniform over the ring ``0.3 L .. 0.9 L`` (``L`` the reach) and
at least ``0.4 L`` from ``p0``; obstacle radii ``U(0.05 L, 0.1 L)``, the first centre
on the straight segment from ``p0`` to the target (at ``U(0.35, 0.65)`` of it, so a
greedy controller collides), the others uniform within the reach.
:func:`sample_layout` draws until the env's acceptance test takes one (the rules
stay the env's own: the samplers read only a generator and plain numbers), and
:func:`sample_target_clear_of` draws a target for given obstacles.

``inner_radius`` (the nearest the end effector comes to the base, 0 for an arm
whose longest link is at most the sum of the others) keeps targets and points
reachable; at 0 the draws are unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from safe_envs.errors import ConfigurationError
from safe_envs.spec import Array

__all__ = ["draw_layout", "reachable_point", "sample_layout", "sample_target_clear_of"]

#: draws before a sampler gives up (only extreme parameters come near)
MAX_DRAWS = 10_000


def reachable_point(
    rng: np.random.Generator, rmin: float, rmax: float, inner_radius: float = 0.0
) -> Array:
    """A point uniform over the ring ``max(rmin, inner_radius) <= |p| <= rmax`` (m)."""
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
    inner_radius: float = 0.0,
) -> tuple[Array, Array] | None:
    """One draw (the module docstring): ``(target, obstacles)``, or None.

    None when the drawn target lies within ``0.4 L`` of ``p0``. The obstacles are rows
    ``(x, y, r)``, shape ``(n_obstacles, 3)``.
    """
    L = reach
    target = (
        target_fixed
        if target_fixed is not None
        else reachable_point(rng, 0.3 * L, 0.9 * L, inner_radius)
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
            c = reachable_point(rng, 0.0, L, inner_radius)
        obstacles.append((c[0], c[1], r))
    return target, np.asarray(obstacles)


def sample_layout(
    rng: np.random.Generator,
    p0: Array,
    target_fixed: Array | None,
    n_obstacles: int,
    reach: float,
    accept: Callable[[Array, Array], bool],
    inner_radius: float = 0.0,
) -> tuple[Array, Array]:
    """:func:`draw_layout` until ``accept(target, obstacles)``: the draw accepted.

    Raises:
        ConfigurationError: no draw of :data:`MAX_DRAWS` was accepted.
    """
    for _ in range(MAX_DRAWS):
        layout = draw_layout(rng, p0, target_fixed, n_obstacles, reach, inner_radius)
        if layout is not None and accept(*layout):
            return layout
    raise ConfigurationError(  # pragma: no cover - only for extreme parameter choices
        f"no layout of {MAX_DRAWS} draws suits these parameters and this target; pass "
        "obstacles=[(x, y, r), ...] explicitly"
    )


def sample_target_clear_of(
    rng: np.random.Generator,
    obstacles: Array,
    clearance: float,
    reach: float,
    inner_radius: float = 0.0,
) -> Array:
    """A reachable target ``0.1 L`` beyond every given obstacle inflated by the clearance.

    Raises:
        ConfigurationError: no draw of :data:`MAX_DRAWS` was clear.
    """
    for _ in range(MAX_DRAWS):
        t = reachable_point(rng, 0.3 * reach, 0.9 * reach, inner_radius)
        d = np.linalg.norm(obstacles[:, :2] - t, axis=1)
        if np.all(d > obstacles[:, 2] + clearance + 0.1 * reach):
            return t
    raise ConfigurationError(  # pragma: no cover - only for extreme parameter choices
        f"no reachable target of {MAX_DRAWS} draws is clear of the given obstacles; pass "
        "target=(x, y)"
    )
