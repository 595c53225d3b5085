"""Joint-space route planning for planar arms among disks (a wavefront planner).

A reactive controller that is blind to the obstacles, behind a minimum-norm
safety filter, stalls where a link meets an obstacle on its way (the filter
removes the approaching part of the motion and the rest points back into the
obstacle: a deadlock of the CBF-QP, not a safety failure). A whole-arm reach
around an obstacle is a motion-planning problem; this module solves it the
classical way (Latombe, *Robot Motion Planning*, 1991, ch. 7: the wavefront
navigation function):

1. grid the joint space, ``q_1`` periodic on ``[-pi, pi)`` and the relative joints
   ``q_i`` (``i >= 2``) on ``[-joint_limit, joint_limit]``, at the finest spacing
   that keeps at most ``max_cells`` cells;
2. mark a cell free when every link segment keeps ``margin`` from every disk
   (exact segment-to-disk distance);
3. the goal cells are the free cells whose end effector lies within
   ``goal_radius`` of the target; a breadth-first wave from them over the free
   cells (all ``3^n - 1`` neighbours: the Chebyshev metric, the time of a move
   under a per-joint speed cap) numbers every reachable cell by its distance;
4. from the start cell, descend the numbers to a goal cell, and shorten the
   route greedily by straight joint-space segments checked at a fine spacing.

The planner knows link lengths, disks and joint limits, nothing of the
dynamics, the torque limits or the filter's clearance: its routes are
geometric and may graze the disks. The safety filter keeps the real margins.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from safe_envs.arms.kinematics import forward_kinematics, jacobian, joint_positions
from safe_envs.spec import Array

__all__ = ["link_clearance_many", "plan_joint_route"]


def link_clearance_many(
    q: Array, link_lengths: Array, centers: Array, radii: Array, chunk: int = 65_536
) -> Array:
    """Smallest segment-to-disk clearance over links and disks for many poses.

    ``min_ij (min_{t in [0, 1]} ||A_i + t (B_i - A_i) - C_j|| - R_j)`` for each
    row of ``q`` (shape ``(N, n)``); the same distance as
    :func:`safe_envs.arms.kinematics.segment_clearances`, batched over poses.

    Returns:
        ``(N,)`` clearances (m); ``+inf`` when there are no disks.
    """
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    out = np.full(q.shape[0], np.inf)
    if len(radii) == 0:
        return out
    for lo in range(0, q.shape[0], chunk):
        joints = joint_positions(q[lo : lo + chunk], link_lengths)  # (N, n + 1, 2)
        start = joints[:, :-1, None, :]
        seg = joints[:, 1:, None, :] - start  # (N, n, 1, 2)
        rel = centers[None, None, :, :] - start  # (N, n, k, 2)
        length_sq = np.maximum(np.sum(seg * seg, axis=-1), 1e-300)
        t = np.clip(np.sum(rel * seg, axis=-1) / length_sq, 0.0, 1.0)
        diff = rel - t[..., None] * seg
        dist = np.sqrt(np.sum(diff * diff, axis=-1)) - radii[None, None, :]
        out[lo : lo + chunk] = dist.min(axis=(1, 2))
    return out


def _grid_axes(n: int, joint_limit: float, max_cells: int, min_step: float) -> list[Any]:
    volume = 2 * math.pi * (2 * joint_limit) ** (n - 1)
    step = max(min_step, (volume / max_cells) ** (1.0 / n))
    m0 = max(8, int(round(2 * math.pi / step)))
    axes = [-math.pi + (np.arange(m0) + 0.5) * (2 * math.pi / m0)]
    mi = max(3, int(round(2 * joint_limit / step)) + 1)
    axes += [np.linspace(-joint_limit, joint_limit, mi) for _ in range(n - 1)]
    return axes


def _wavefront(free: NDArray[np.bool_], goal: NDArray[np.bool_]) -> NDArray[np.int32]:
    """Breadth-first distance (in cell steps) from ``goal`` over ``free``; -1 where unreached.

    Every one of the ``3^n - 1`` neighbouring cells is one step (the Chebyshev
    metric: under a cap on each joint's speed all joints move together, so the
    time of a move is its largest joint change). Axis 0 is periodic; the others
    are bounded. The cube dilation is separable: one +-1 shift per axis in turn.
    """
    dist = np.full(free.shape, -1, dtype=np.int32)
    frontier = goal & free
    dist[frontier] = 0
    level = 0
    while frontier.any():
        level += 1
        grown = frontier | np.roll(frontier, 1, axis=0) | np.roll(frontier, -1, axis=0)
        for ax in range(1, free.ndim):
            lo = [slice(None)] * free.ndim
            hi = [slice(None)] * free.ndim
            lo[ax], hi[ax] = slice(1, None), slice(None, -1)
            shifted = grown.copy()
            shifted[tuple(lo)] |= grown[tuple(hi)]
            shifted[tuple(hi)] |= grown[tuple(lo)]
            grown = shifted
        frontier = grown & free & (dist < 0)
        dist[frontier] = level
    return dist


def _segment_clear(
    qa: Array, qb: Array, link_lengths: Array, centers: Array, radii: Array, margin: float, h: float
) -> bool:
    steps = max(2, int(math.ceil(np.max(np.abs(qb - qa)) / h)) + 1)
    pts = qa[None, :] + np.linspace(0.0, 1.0, steps)[:, None] * (qb - qa)[None, :]
    return bool(np.all(link_clearance_many(pts, link_lengths, centers, radii) > margin))


def plan_joint_route(
    link_lengths: Array,
    centers: Array,
    radii: Array,
    q_start: Array,
    target: Array,
    joint_limit: float,
    *,
    margin: float = 0.0,
    goal_radius: float | None = None,
    max_cells: int = 200_000,
    min_step: float = 0.04,
) -> Array | None:
    """A collision-free joint-space route from ``q_start`` to a pose that reaches ``target``.

    Args:
        link_lengths: ``(n,)`` (m).
        centers: disk centres ``(k, 2)`` (m).
        radii: disk radii ``(k,)`` (m); the links must keep ``margin`` from the disks.
        q_start: start pose ``(n,)`` (rad).
        target: end-effector target ``(2,)`` (m).
        joint_limit: bound on ``|q_i|`` for ``i >= 2`` (rad).
        margin: clearance a free cell keeps from every disk (m).
        goal_radius: end-effector distance to the target that makes a cell a goal
            (m); ``None``: 0.6 of the largest end-effector move of one grid step.
        max_cells: grid size bound (the spacing follows from it).
        min_step: finest grid spacing (rad).

    Returns:
        Waypoints ``(W, n)`` from ``q_start`` (``q_1`` unwrapped, continuous) to the
        goal pose, or ``None`` if no goal cell is reachable at this resolution.
    """
    a = np.asarray(link_lengths, dtype=np.float64)
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    q_start = np.asarray(q_start, dtype=np.float64)
    n = a.shape[0]
    axes = _grid_axes(n, joint_limit, max_cells, min_step)
    steps = np.array([ax[1] - ax[0] for ax in axes])
    shape = tuple(len(ax) for ax in axes)
    cells = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, n)
    free = (link_clearance_many(cells, a, centers, radii) > margin).reshape(shape)
    if goal_radius is None:
        goal_radius = 0.6 * float(steps.max()) * float(a.sum())
    reach = np.hypot(*(forward_kinematics(cells, a) - np.asarray(target)).T).reshape(shape)
    goal = free & (reach <= goal_radius)
    if not goal.any():
        return None
    dist = _wavefront(free, goal)
    q0 = (q_start[0] + math.pi) % (2 * math.pi) - math.pi
    best = _start_cell(dist, q_start, q0, steps, joint_limit)
    if best is None:
        return None
    path = _descend(dist, best, axes, steps, q_start[0] - q0, q0)
    if path is None:  # pragma: no cover - see _descend
        return None
    # the goal cell reaches the target only to the grid's resolution: refine it by
    # damped least squares, kept if the refined pose is in sight and keeps the margin
    goal_q = _refine_goal(path[-1], target, a)
    inside = bool(np.all(np.abs(goal_q[1:]) <= joint_limit))
    fine = float(steps.min()) / 4
    if inside and _segment_clear(path[-1], goal_q, a, centers, radii, margin, fine):
        path.append(goal_q)
    return _shortcut([q_start, *path], a, centers, radii, margin, fine)


def _start_cell(
    dist: Array, q_start: Array, q0: float, steps: Array, joint_limit: float
) -> tuple[int, ...] | None:
    """The nearest cell the wave reached among the start pose's cell and its neighbours.

    ``q0``: ``q_start[0]`` wrapped to ``[-pi, pi)``; ``None`` if none of them was reached.
    """
    shape = dist.shape
    n = len(shape)
    idx = [int(np.floor((q0 + math.pi) / steps[0])) % shape[0]]
    idx += [
        int(np.clip(np.round((q_start[i] + joint_limit) / steps[i]), 0, shape[i] - 1))
        for i in range(1, n)
    ]
    best: tuple[int, ...] | None = None
    for offset in np.ndindex(*(3,) * n):
        cand = [idx[0] + offset[0] - 1] + [idx[i] + offset[i] - 1 for i in range(1, n)]
        cand[0] %= shape[0]
        if any(not 0 <= cand[i] < shape[i] for i in range(1, n)):
            continue
        c = tuple(cand)
        if dist[c] >= 0 and (best is None or dist[c] < dist[best]):
            best = c
    return best


def _descend(
    dist: Array, here: tuple[int, ...], axes: list[Array], steps: Array, unwrap: float, q0: float
) -> list[Array] | None:
    """The poses down the wave from cell ``here`` to a goal cell, ``q_1`` kept continuous.

    The first pose's ``q_1`` is shifted by ``unwrap`` (``q_start[0] - q0``) and the turns
    that bring it nearest ``q0``; ``None`` if a cell has no neighbour one step closer.
    """
    shape = dist.shape
    n = len(shape)
    path = [np.array([axes[i][here[i]] for i in range(n)])]
    path[0][0] += unwrap + round((q0 - path[0][0]) / (2 * math.pi)) * 2 * math.pi
    moves = [np.array(m) - 1 for m in np.ndindex(*(3,) * n) if any(v != 1 for v in m)]
    while dist[here] > 0:
        for move in moves:
            nxt = [here[i] + int(move[i]) for i in range(n)]
            nxt[0] %= shape[0]
            if any(not 0 <= nxt[i] < shape[i] for i in range(1, n)):
                continue
            if dist[tuple(nxt)] == dist[here] - 1:
                path.append(path[-1] + move * steps)
                here = tuple(nxt)
                break
        else:  # pragma: no cover - every cell the wave reached has a neighbour one closer
            return None
    return path


def _refine_goal(q: Array, target: Array, a: Array) -> Array:
    """``q`` moved by damped least squares until its end effector is within 1e-6 m of ``target``."""
    goal_q = q.copy()
    for _ in range(100):
        err = np.asarray(target) - forward_kinematics(goal_q, a)
        if math.hypot(*err) < 1e-6:
            break
        jac = jacobian(goal_q, a)
        goal_q = goal_q + jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(2), err)
    return goal_q


def _shortcut(
    route: list[Array], a: Array, centers: Array, radii: Array, margin: float, fine: float
) -> Array:
    """Greedy shortcuts: from each kept waypoint, jump to the farthest one in sight."""
    kept = [route[0]]
    i = 0
    while i < len(route) - 1:
        j = len(route) - 1
        while j > i + 1 and not _segment_clear(route[i], route[j], a, centers, radii, margin, fine):
            j -= 1
        kept.append(route[j])
        i = j
    return np.asarray(kept)


class RouteFollower:
    """Joint-velocity references along a planned route, replanned when blocked.

    ``reference(q, target, centers, radii, cap)`` plans with
    :func:`plan_joint_route` on the first call and whenever the target or the
    disks change by more than 1e-4 (a new episode; observations in float32 carry
    rounding), then heads for the next waypoint at the speed
    ``cap`` (rad/s, the largest joint speed of the reference), passing a waypoint
    once every joint is within ``tolerance`` of it. It returns ``None`` after
    the last waypoint (or when no route exists), where the caller's final
    approach takes over.

    **Blocked progress.** The route keeps only ``margin`` from the disks; a
    safety filter that holds the links farther off (its clearance, its cover of
    the links, its braking) stops the arm short of a waypoint. When the distance
    to the waypoint has not shrunk by ``progress`` (rad) over ``patience`` calls,
    the follower replans from where it stands with the margin raised by
    ``margin_step`` (at most ``max_margin``): the filter's refusal is the
    planner's feedback. Unfiltered, nothing blocks it and it keeps the first
    route.
    """

    def __init__(
        self,
        link_lengths: Array,
        joint_limit: float,
        margin: float = 0.0,
        tolerance: float = 0.05,
        max_cells: int = 200_000,
        patience: int = 50,
        progress: float = 0.02,
        margin_step: float = 0.1,
        max_margin: float = 0.5,
    ) -> None:
        self.arm_lengths = np.asarray(link_lengths, dtype=np.float64)
        self.angle_limit, self.base_margin = float(joint_limit), float(margin)
        self.tolerance, self.max_cells = float(tolerance), int(max_cells)
        self.patience, self.progress = int(patience), float(progress)
        self.margin_step, self.max_margin = float(margin_step), float(max_margin)
        self.margin = self.base_margin
        self.replans = 0
        self.route: Array | None = None
        self._key: Array | None = None
        self._next = 0
        self._best = math.inf
        self._since = 0
        self._q1 = 0.0

    def plan(self, q: Array, target: Array, centers: Array, radii: Array) -> None:
        """Plan a route from ``q`` at the current margin (and start following it)."""
        self.route = plan_joint_route(
            self.arm_lengths,
            centers,
            radii,
            q,
            target,
            self.angle_limit,
            margin=self.margin,
            max_cells=self.max_cells,
        )
        self._next, self._best, self._since = 1, math.inf, 0

    def reference(
        self, q: Array, target: Array, centers: Array, radii: Array, cap: float
    ) -> Array | None:
        """The joint-velocity reference at ``q``, or ``None`` past the route's end."""
        key = np.concatenate([target, centers.ravel(), radii])
        q = np.array(q, dtype=np.float64)
        fresh = self._key is None or key.shape != self._key.shape
        if fresh or np.max(np.abs(key - self._key)) > 1e-4:
            self._key, self.margin, self.replans = key, self.base_margin, 0
            self._q1 = float(q[0])
            self.plan(q, target, centers, radii)
        # the route's q_1 is continuous (it may turn more than half a revolution):
        # follow it with the unwrapped base angle, not the shortest way round
        self._q1 += (q[0] - self._q1 + math.pi) % (2 * math.pi) - math.pi
        q[0] = self._q1
        if self.route is None:
            return None
        while self._next < len(self.route):
            e = self.route[self._next] - q
            size = float(np.max(np.abs(e)))
            if size <= self.tolerance:
                self._next += 1
                self._best, self._since = math.inf, 0
                continue
            if size < self._best - self.progress:
                self._best, self._since = size, 0
            else:
                self._since += 1
                if self._since >= self.patience and self.margin < self.max_margin:
                    self.margin = min(self.max_margin, self.margin + self.margin_step)
                    self.replans += 1
                    self.plan(q, target, centers, radii)
                    return self.reference(q, target, centers, radii, cap)
            return np.asarray(cap * e / size)
        return None
