"""TorqueArmReach's layouts: the target and obstacles an episode samples at reset.

Two parts behind a small interface. The draw (:func:`_sample_layout`,
:func:`_sample_target`, :func:`_random_point`) is ArmReach's: a target reachable and
away from the start, the first obstacle on the straight end-effector path to it (so a
greedy controller collides), radii ``U(0.05 L, 0.1 L)``; it reads only the generator,
the start, the reach and the clearance, and asks a given acceptance test about each
draw. The torque arm's acceptance test (:func:`_layout_accepted`): a layout in the
certified region, the target clear of every obstacle, the start pose in the certified
set with a margin and the target pose (reached by damped least squares from the start)
with every link clear and every joint inside its limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from safe_envs.arms.kinematics import forward_kinematics, jacobian
from safe_envs.errors import ConfigurationError
from safe_envs.spec import Array
from safe_envs.torque_arm.barriers import _obstacles
from safe_envs.torque_arm.design import TorqueArmDesign
from safe_envs.torque_arm.region import _layout_reasons, _start_certified

__all__: list[str] = []


# ---------------------------------------------------------------------- the draw
def _random_point(rng: np.random.Generator, rmin: float, rmax: float) -> Array:
    """A point uniform over the ring ``rmin <= |p| <= rmax`` (m)."""
    rad = math.sqrt(rng.uniform(rmin**2, rmax**2))
    ang = rng.uniform(-math.pi, math.pi)
    return np.array([rad * math.cos(ang), rad * math.sin(ang)])


def _sample_target(
    rng: np.random.Generator, reach: float, clearance: float, obstacles: Array
) -> Array:
    """A reachable target ``0.1 reach`` beyond every obstacle's clearance (given obstacles)."""
    for _ in range(10_000):
        t = _random_point(rng, 0.3 * reach, 0.9 * reach)
        d = np.hypot(*(obstacles[:, :2] - t).T)
        if np.all(d > obstacles[:, 2] + clearance + 0.1 * reach):
            return t
    raise ConfigurationError("no reachable target clear of the given obstacles")


def _sample_layout(
    rng: np.random.Generator,
    p0: Array,
    reach: float,
    n_obstacles: int,
    target_fixed: Array | None,
    accept: Callable[[Array, Array], bool],
) -> tuple[Array, Array]:
    """``(target, obstacles)``: the first draw from the start ``p0`` that ``accept`` takes.

    Each draw: the target (``target_fixed``, or uniform over ``0.3 .. 0.9`` of the reach
    and at least ``0.4`` reach from ``p0``), then ``n_obstacles`` rows ``(x, y, r)`` with
    ``r ~ U(0.05 L, 0.1 L)``: the first centred on the straight path from ``p0`` to the
    target (at ``U(0.35, 0.65)`` of it), the others anywhere within the reach.
    ``accept(target, obstacles)`` is the env's acceptance test.
    """
    L = reach
    for _ in range(10_000):
        target = target_fixed if target_fixed is not None else _random_point(rng, 0.3 * L, 0.9 * L)
        seg = target - p0
        if target_fixed is None and np.hypot(*seg) < 0.4 * L:
            continue
        rows = []
        for j in range(n_obstacles):
            r = rng.uniform(0.05 * L, 0.1 * L)
            c = p0 + rng.uniform(0.35, 0.65) * seg if j == 0 else _random_point(rng, 0.0, L)
            rows.append((c[0], c[1], r))
        arr = np.asarray(rows)
        if accept(target, arr):
            return target, arr
    raise ConfigurationError(  # pragma: no cover - extreme parameters only
        "could not sample a certified layout; pass obstacles=[(x, y, r), ...]"
    )


# ---------------------------------------------------------------------- the acceptance test
def _reach_pose(lengths: Array, q0: Array, target: Array) -> Array:
    """Damped least squares from ``q0`` to ``target`` (the pose the nominal heads for)."""
    q = q0.copy()
    for _ in range(200):
        err = target - forward_kinematics(q, lengths)
        if np.hypot(*err) < 1e-4:
            break
        jac = jacobian(q, lengths)
        q = q + jac.T @ np.linalg.solve(jac @ jac.T + 0.01 * np.eye(2), 0.5 * err)
    return q


def _layout_accepted(d: TorqueArmDesign, q0: Array, target: Array, arr: Array) -> bool:
    """Whether a drawn layout suits an episode from the start pose ``q0`` (module docstring).

    In the certified region (obstacles clear of the base), the target ``0.1 L`` beyond
    every obstacle's clearance, every cover point of the start ``0.1 L`` and of the
    target pose ``0.05 L`` outside its inflated radius, the target pose's joints ``0.1``
    rad inside their limits.
    """
    L = d.reach
    if _layout_reasons(d, arr):
        return False
    dist_t = np.hypot(*(arr[:, :2] - target).T)
    if np.any(dist_t < arr[:, 2] + d.clearance + 0.1 * L):
        return False
    obstacles = _obstacles(d, arr)
    if not _start_certified(d, obstacles, q0, 0.1 * L):
        return False
    goal = _reach_pose(d.lengths, q0, target)
    return _start_certified(d, obstacles, goal, 0.05 * L) and not np.any(
        np.abs(goal[1:]) > d.joint_limit - 0.1
    )
