"""The joint-space wavefront planner and its route follower (safe_envs.arms.planning)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from safe_envs.arms.kinematics import forward_kinematics, segment_clearances
from safe_envs.arms.planning import (
    RouteFollower,
    _wavefront,
    link_clearance_many,
    plan_joint_route,
)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_batched_clearance_equals_the_segment_distance(n: int) -> None:
    rng = np.random.default_rng(n)
    a = rng.uniform(0.5, 1.5, n)
    centers = rng.uniform(-2, 2, (3, 2))
    radii = rng.uniform(0.05, 0.4, 3)
    q = rng.uniform(-math.pi, math.pi, (200, n))
    ref = np.array([segment_clearances(x, a, centers, radii)[0].min() for x in q])
    np.testing.assert_allclose(link_clearance_many(q, a, centers, radii, chunk=37), ref, atol=1e-12)
    assert np.all(np.isinf(link_clearance_many(q, a, np.zeros((0, 2)), np.zeros(0))))


def test_wavefront_is_the_chebyshev_distance_with_a_periodic_first_axis() -> None:
    shape = (7, 5, 4)
    free = np.ones(shape, dtype=bool)
    goal = np.zeros(shape, dtype=bool)
    goal[0, 2, 1] = True
    dist = _wavefront(free, goal)
    for i, j, k in itertools.product(*(range(m) for m in shape)):
        d0 = min(abs(i - 0), shape[0] - abs(i - 0))  # periodic
        assert dist[i, j, k] == max(d0, abs(j - 2), abs(k - 1))
    # a wall across the bounded axis 1 leaves the far side unreached
    free[:, 3, :] = False
    dist = _wavefront(free, goal)
    assert np.all(dist[:, 4, :] == -1) and np.all(dist[:, 3, :] == -1)
    assert np.all(dist[:, :3, :] >= 0)


def _route_clear_at_cells(route: np.ndarray, a, centers, radii, margin) -> bool:
    return bool(np.all(link_clearance_many(route[1:], a, centers, radii) > margin))


@pytest.mark.parametrize("n", [2, 3, 4])
def test_routes_reach_the_target_around_an_obstacle(n: int) -> None:
    a = np.ones(n)
    q0 = np.zeros(n)  # stretched along +x
    target = np.array([-0.8 * n, 0.3])  # behind the base: the arm must swing round
    centers = np.array([[0.0, 0.6 * n]])  # blocks the swing over the top
    radii = np.array([0.3])
    route = plan_joint_route(a, centers, radii, q0, target, joint_limit=2.6, margin=0.05)
    assert route is not None
    np.testing.assert_array_equal(route[0], q0)
    np.testing.assert_allclose(forward_kinematics(route[-1], a), target, atol=1e-6)
    assert _route_clear_at_cells(route, a, centers, radii, 0.05)
    assert np.all(np.abs(route[:, 1:]) <= 2.6 + 1e-9)
    # the obstacle over the top sends the base joint the other way round (q_1 decreasing)
    assert route[-1, 0] < -math.pi / 2
    # densely along each segment the links stay clear of the disk itself
    for qa, qb in itertools.pairwise(route):
        pts = qa + np.linspace(0, 1, 200)[:, None] * (qb - qa)
        assert np.all(link_clearance_many(pts, a, centers, radii) > 0.0)


def test_no_route_when_the_target_is_inside_an_obstacle() -> None:
    a = np.ones(3)
    target = np.array([1.5, 1.5])
    route = plan_joint_route(
        a, np.array([[1.5, 1.5]]), np.array([0.3]), np.zeros(3), target, joint_limit=2.6
    )
    assert route is None


def test_follower_follows_the_planned_turn_past_half_a_revolution() -> None:
    a = np.ones(2)
    centers, radii = np.array([[0.0, 1.5]]), np.array([0.3])
    target = np.array([-1.2, -0.9])
    f = RouteFollower(a, joint_limit=2.6, margin=0.05)
    q = np.zeros(2)
    ref = f.reference(q, target, centers, radii, cap=0.5)
    assert f.route is not None and ref is not None
    turn = f.route[-1, 0] - f.route[0, 0]
    assert np.sign(ref[0]) == np.sign(turn)
    # drive the joints along the references (wrapping q_1 as an env does)
    dt, calls = 0.02, 0
    while ref is not None and calls < 5000:
        q = q + dt * ref
        q[0] = (q[0] + math.pi) % (2 * math.pi) - math.pi
        ref = f.reference(q, target, centers, radii, cap=0.5)
        calls += 1
    assert ref is None and f.replans == 0
    assert np.linalg.norm(forward_kinematics(q, a) - target) < 0.1


def test_follower_replans_with_a_larger_margin_when_blocked() -> None:
    a = np.ones(3)
    centers, radii = np.array([[0.5, 2.0]]), np.array([0.2])
    target = np.array([-1.5, 1.5])
    f = RouteFollower(a, joint_limit=2.6, margin=0.0, patience=10, margin_step=0.2, max_margin=0.4)
    q = np.array([0.0, 0.5, 0.5])
    for _ in range(11):  # the arm does not move: a filter holds it
        f.reference(q, target, centers, radii, cap=0.5)
    assert f.replans == 1 and f.margin == pytest.approx(0.2)
    for _ in range(30):
        f.reference(q, target, centers, radii, cap=0.5)
    assert f.replans == 2 and f.margin == pytest.approx(0.4)  # capped at max_margin
    # a new layout (a new episode) starts again from the base margin
    f.reference(q, target + 0.1, centers, radii, cap=0.5)
    assert f.replans == 0 and f.margin == 0.0
    # float32 rounding of the same layout is not a new episode
    f.reference(q, (target + 0.1).astype(np.float32).astype(float), centers, radii, cap=0.5)
    assert f.replans == 0 and f._next == 1
