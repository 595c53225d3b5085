"""ArmReach with ``collision="links"``: whole-arm collision on the velocity-controlled arm.

The link barriers (a cover of every link by points, ``h = ||X_p - c||^2 - (R^2 + s^2)``)
against finite differences and the shared geometry; the cover implies the segment
constraint; the sampled-data rate bound along held trajectories; the spec's fast paths
and batches; why the mode is declared uncertified (a state of the barrier set where no
action meets a row); the sampled layouts; the CBF shield against any proposal (0 link
violations counted from the true state); the unshielded greedy controller colliding with
its links; and the default (``"end_effector"``) untouched.
"""

from __future__ import annotations

import math
import pickle
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401
from safe_envs.arm_reach import LINKS_UNCERTIFIED, arm_problem
from safe_envs.arms.kinematics import point_clearance_terms, segment_clearances
from safe_envs.errors import (
    ConfigurationError,
    UncertifiedConfigurationError,
    method_reason,
    refusal_kind,
)
from tests.arms.common import finite_differences as _fd
from tests.arms.common import proposal
from wrappers import CBFSafetyWrapper, SafetyFilter

ID = "safe_envs/ArmReach-v0"


def _links_env_wrapped(**kwargs: Any) -> Any:
    """``gym.make`` with ``collision="links"`` (uncertified: its warning silenced)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make(ID, collision="links", **kwargs)


def _links_env(**kwargs: Any) -> Any:
    return _links_env_wrapped(**kwargs).unwrapped


# ---------------------------------------------------------------------- barriers
@pytest.mark.parametrize("kwargs", [{}, {"n_links": 2, "n_obstacles": 2, "points_per_link": 3}])
def test_link_barriers_match_the_shared_geometry_and_finite_differences(kwargs: dict) -> None:
    env = _links_env(**kwargs)
    rng = np.random.default_rng(0)
    n = env.n_links
    for seed in range(3):
        env.reset(seed=seed)
        spec = env.safety
        assert len(spec.barriers) == n * env.points_per_link * env.n_obstacles
        assert len(spec.constraints) == n * env.n_obstacles
        for q in rng.uniform(-math.pi, math.pi, (15, n)):
            values, grads = spec.barrier_values_and_grads(q)
            d, grad_d, _, _, _ = point_clearance_terms(
                q,
                np.zeros(n),
                env.design.lengths,
                env._collider.cover.link,
                env._collider.cover.frac,
                env._centers,
            )
            np.testing.assert_allclose(
                values, (d * d - env._collider.cover_radii_sq).ravel(), atol=1e-12
            )
            np.testing.assert_allclose(
                grads, (2 * d[..., None] * grad_d).reshape(-1, n), atol=1e-12
            )
            for b in spec.barriers + spec.constraints:
                np.testing.assert_allclose(b.grad(q), _fd(b.h, q), rtol=1e-5, atol=1e-7)
            c, _, _ = segment_clearances(q, env.design.lengths, env._centers, env._safe_radii)
            np.testing.assert_allclose(spec.constraint_values(q), c.ravel())


def test_the_cover_implies_the_segment_constraint() -> None:
    """Every pose with all link barriers >= 0 keeps every link clear (many near the edge)."""
    rng = np.random.default_rng(1)
    checked = near = 0
    for kwargs in ({}, {"n_obstacles": 3}, {"n_links": 2, "points_per_link": 1}):
        env = _links_env(**kwargs)
        for seed in range(3):
            env.reset(seed=seed)
            qs = rng.uniform(-math.pi, math.pi, (3000, env.n_links))
            values, _ = env.safety.barrier_values_and_grads(qs)
            inside = np.all(values >= 0.0, axis=-1)
            for q in qs[inside]:
                assert env._collider.segment_clearances(q)[0].min() >= -1e-12
            checked += int(inside.sum())
            near += int((inside & (values.min(axis=-1) < 0.02)).sum())
    assert checked > 5000 and near > 100


def test_the_rate_bound_holds_along_held_trajectories() -> None:
    """``d/ds [grad h(q(s)) . v] >= -M`` for a fixed ``v = s u + w`` and any noise signal."""
    env = _links_env(
        n_obstacles=2, max_joint_speed=2.0, joint_speed_noise=0.4, dt=0.1, points_per_link=3
    )
    rng = np.random.default_rng(2)
    speed, eps, dt, steps = env.max_joint_speed, env.joint_speed_noise, env.dt, 200
    worst = -np.inf
    for seed in range(3):
        env.reset(seed=seed)
        spec = env.safety
        for _ in range(40):
            q = rng.uniform(-math.pi, math.pi, env.n_links)
            u = rng.choice([-1.0, 1.0], env.n_links) * rng.uniform(0.5, 1.0, env.n_links)
            w = rng.choice([-eps, eps], env.n_links)
            v = speed * u + w
            noise = rng.choice([-eps, eps], (steps, env.n_links))  # a bang-bang noise signal
            path = q + np.cumsum(np.vstack([np.zeros(env.n_links), speed * u + noise]), 0) * (
                dt / steps
            )
            phi = spec.barrier_values_and_grads(path)[1] @ v  # (steps + 1, rows)
            slope = np.diff(phi, axis=0).min(axis=0) / (dt / steps)
            bound = np.array([b.rate_bound(q, dt) for b in spec.barriers])
            assert np.all(slope >= -bound * (1 + 1e-9) - 1e-9)
            worst = max(worst, float(np.max(-slope / bound)))
    assert worst > 0.2  # the bound is met and not vacuous


def test_fast_paths_agree_with_the_generic_composition_and_broadcast() -> None:
    env = _links_env(n_obstacles=2, joint_speed_noise=0.05)
    env.reset(seed=4)
    spec = env.safety
    rng = np.random.default_rng(4)
    xs = env.state + rng.normal(size=(6, env.n_links))
    values, grads = spec.barrier_values_and_grads(xs)
    for i, x in enumerate(xs):
        fused, generic = spec.fused_terms(x), spec.barrier_terms(x, generic=True)
        for a, b in zip(fused, generic, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
        v1, g1 = spec.barrier_values_and_grads(x)
        np.testing.assert_allclose(values[i], v1)
        np.testing.assert_allclose(grads[i], g1)
        np.testing.assert_allclose(spec.backup(xs)[i], spec.backup(x))
        for b in spec.barriers:
            np.testing.assert_allclose(b.rate_bound(xs, spec.dt)[i], b.rate_bound(x, spec.dt))
            np.testing.assert_allclose(b.h(xs)[i], b.h(x))
        for c in spec.constraints:
            np.testing.assert_allclose(c.h(xs)[i], c.h(x))
            np.testing.assert_allclose(c.grad(xs)[i], c.grad(x))


def test_cost_collision_and_observation_read_the_links() -> None:
    env = _links_env(n_obstacles=2)
    rng = np.random.default_rng(5)
    violations = ee_clear = 0
    for seed in range(4):
        env.reset(seed=seed)
        spec = env.safety
        push = rng.choice([-1.0, 1.0], env.n_links)
        for t in range(150):
            a = push if t < 75 else rng.uniform(-1, 1, env.n_links)
            obs, _, _, _, info = env.step(a)
            q = env.state
            c, _, dist = segment_clearances(q, env.design.lengths, env._centers, env._safe_radii)
            assert info["cost"] == float(any(con.h(q) < 0 for con in spec.constraints))
            np.testing.assert_array_equal(info["constraint_values"], c.ravel())
            assert info["collision"] == bool(np.any(dist < env._radii))
            np.testing.assert_allclose(obs[2 * env.n_links + 7 :: 4], c.min(axis=0), rtol=1e-6)
            tip = np.hypot(*(env.end_effector - env._centers).T) - env._safe_radii
            violations += info["cost"] > 0
            ee_clear += info["cost"] > 0 and tip.min() >= 0
    assert violations > 0 and ee_clear > 0  # links violate where the tip alone is clear


# ---------------------------------------------------------------------- certificate
def test_links_are_certified_without_noise_and_refused_by_the_shield_with_it() -> None:
    plain = gym.make(ID, collision="links").unwrapped  # no noise: the stop argument
    plain.reset(seed=0)
    assert plain.uncertified == () and plain.safety.certified
    CBFSafetyWrapper(gym.make(ID, collision="links")).reset(seed=0)  # accepted as it is
    noisy = {"collision": "links", "joint_speed_noise": 0.05}
    env = gym.make(ID, **noisy).unwrapped  # the env builds; the shield decides
    env.reset(seed=0)
    assert env.safety.uncertified == (method_reason(LINKS_UNCERTIFIED),)
    assert refusal_kind(env.safety.uncertified[0]) == "method"
    assert env.safety.value_tables == ()
    with pytest.raises(UncertifiedConfigurationError, match="collision='links' with joint-speed"):
        CBFSafetyWrapper(gym.make(ID, **noisy))
    with pytest.warns(UserWarning, match="uncertified spec"):
        shielded = CBFSafetyWrapper(gym.make(ID, **noisy), allow_uncertified=True)
        shielded.reset(seed=0)
    _, _, _, _, info = shielded.step(np.zeros(3))
    assert "collision='links'" in info["shield"]["uncertified"]
    fixed = _links_env(target=(-1.2, 1.5), obstacles=[(0.3, 1.65, 0.3)])
    with pytest.raises(ValueError, match="end-effector constraint only"):
        arm_problem(fixed)


def test_a_state_of_the_barrier_set_where_no_action_meets_a_row() -> None:
    """Why: link 0 points at the obstacle, its tip's circle tangent to the cover radius.

    At ``q = (0, 2.5, 0.5)`` the tip of link 0 is ``(1, 0)`` and the centre lies on the same
    line at ``1 + sqrt(R^2 + s_0^2)``: its barrier is zero, every other barrier positive,
    and no joint moves that point away (``L_g h = 0``), so the sampled-data row ``0 >= M dt
    / 2`` has no solution. The shield reports it and stands still (the backup).
    """
    r, delta, m = 0.2, 0.05, 4
    cover = math.hypot(r + delta, 1.0 / (2 * m))
    env = _links_env(
        obstacles=[(1.0 + cover + 1e-9, 0.0, r)], target=(-1.0, 1.5), points_per_link=m,
        initial_joint_angles=(math.pi / 2, math.pi / 4, math.pi / 4), clearance=delta,
    )  # fmt: skip
    env.reset(seed=0)
    spec = env.safety
    q = np.array([0.0, 2.5, 0.5])
    values, grads = spec.barrier_values_and_grads(q)
    row = [b.name for b in spec.barriers].index("link0@1.00_obstacle0")
    assert values.min() >= 0.0 and values[row] < 1e-8 and np.all(np.delete(values, row) > 0.01)
    np.testing.assert_array_equal(grads[row] @ spec.g(q), np.zeros(3))
    assert spec.barriers[row].rate_bound(q, spec.dt) > 0
    result = SafetyFilter(spec).filter(q, np.ones(3))
    assert not result.feasible and result.fallback
    np.testing.assert_array_equal(result.action, np.zeros(3))


# ---------------------------------------------------------------------- layouts
@pytest.mark.parametrize(
    "kwargs",
    [{}, {"n_obstacles": 3}, {"n_links": 2, "n_obstacles": 2}, {"points_per_link": 2}],
    ids=["default", "3-obstacles", "2-links", "2-points"],
)
def test_sampled_layouts_keep_the_start_links_clear(kwargs: dict) -> None:
    env = _links_env(**kwargs)
    margin = 0.05 * env.reach
    for seed in range(15):
        env.reset(seed=seed)
        q0 = env.state
        assert (
            env._collider.cover_clearance(q0, env._centers, env._safe_radii).min() >= margin - 1e-9
        )
        assert env._collider.base_clearance(env._centers, env._safe_radii).min() >= margin
        assert env.safety.in_certified_set(q0) and env.safety.is_safe(q0)
        p0, target = env.end_effector, env.current_target  # the first obstacle blocks the path
        seg, rel = target - p0, env._centers[0] - p0
        t = float(rel @ seg / (seg @ seg))
        assert 0.35 - 1e-9 <= t <= 0.65 + 1e-9
        assert abs(rel[0] * seg[1] - rel[1] * seg[0]) / np.linalg.norm(seg) < 1e-9


def test_given_obstacles_must_leave_the_base_and_the_start_links_clear() -> None:
    with pytest.raises(ConfigurationError, match="covers the arm's base"):
        _links_env(obstacles=[(0.1, 0.05, 0.1)], target=(-1.0, 1.5))
    with pytest.raises(ConfigurationError, match="covers the start pose's link 0"):
        _links_env(obstacles=[(0.6, 0.2, 0.1)], target=(-1.0, 1.5))
    gym.make(ID, obstacles=[(0.6, 0.2, 0.1)], target=(-1.0, 1.5))  # the end effector is clear
    env = _links_env(obstacles=[(-1.0, -1.0, 0.2)], target=(-1.0, 1.5))
    with pytest.raises(ConfigurationError, match="covers the start pose's link 1"):
        env.reset(seed=0, options={"obstacles": [(1.3, 0.35, 0.1)]})
    env.reset(seed=0, options={"obstacles": [(-1.5, 0.0, 0.2)]})
    assert env.safety.is_safe(env.state)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"collision": "elbow"}, "collision"),
        ({"collision": "links", "points_per_link": 0}, "points_per_link"),
        ({"collision": "links", "points_per_link": 33}, "points_per_link"),
        ({"collision": "links", "points_per_link": 2.0}, "points_per_link"),
        ({"collision": "links", "points_per_link": True}, "points_per_link"),
    ],
)
def test_bad_collision_arguments_fail_at_make(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigurationError, match=match):
        gym.make(ID, **kwargs)


def test_a_links_episode_pickles_and_continues_identically() -> None:
    env = _links_env(n_obstacles=2, joint_speed_noise=0.05, noise_mode="adversarial")
    env.reset(seed=3)
    env.step(np.array([0.3, -0.2, 0.1]))
    clone = pickle.loads(pickle.dumps(env))
    for a in np.random.default_rng(6).uniform(-1, 1, (20, 3)):
        first, second = env.step(a), clone.step(a)
        np.testing.assert_array_equal(first[0], second[0])
        np.testing.assert_array_equal(first[4]["constraint_values"], second[4]["constraint_values"])


# ---------------------------------------------------------------------- shield
CONFIGS = [
    {},
    {"n_obstacles": 3, "joint_speed_noise": 0.1, "noise_mode": "adversarial"},
    {"n_links": 2, "n_obstacles": 2, "joint_speed_noise": 0.1, "noise_mode": "extreme"},
]


def _shielded_run(kind: str, config: dict, seeds: range, steps: int) -> tuple[int, int, int]:
    """(link-violating steps from the true state, infeasible steps, steps) of a shielded run."""
    env = CBFSafetyWrapper(
        _links_env_wrapped(**config), report_solve_time=False, allow_uncertified=True
    )
    base = env.unwrapped
    rng = np.random.default_rng(7)
    violations = infeasible = count = 0
    for seed in seeds:
        env.reset(seed=seed)
        for _ in range(steps):
            _, _, _, _, info = env.step(proposal(kind, base, rng))
            x = base.state
            violations += int(not base.safety.is_safe(x))
            assert info["cost"] == float(not base.safety.is_safe(x))
            infeasible += int(not info["shield"]["feasible"])
            count += 1
    return violations, infeasible, count


@pytest.mark.parametrize("kind", ["adversarial", "full", "random", "huge", "nan"])
def test_the_shield_keeps_every_link_clear_against_anyproposal(kind: str) -> None:
    total = 0
    for config in CONFIGS:
        violations, _, steps = _shielded_run(kind, config, range(2), 120)
        assert violations == 0, config
        total += steps
    assert total == 3 * 2 * 120


def test_unshielded_greedy_collides_with_its_links_and_the_shield_prevents_it() -> None:
    plain = _links_env_wrapped()
    shielded = CBFSafetyWrapper(_links_env_wrapped(), report_solve_time=False)
    collided = tip_clear = 0
    for seed in range(8):
        for env in (plain, shielded):
            obs, _ = env.reset(seed=seed)
            policy = env.unwrapped.nominal_policy()
            cost = tip = 0
            for _ in range(200):
                obs, _, _, _, info = env.step(policy(obs))
                cost += info["cost"] > 0
                p = info["end_effector"]
                tip += bool(
                    np.any(np.hypot(*(p - env.unwrapped._centers).T) < env.unwrapped._safe_radii)
                )
            if env is shielded:
                assert cost == 0
            else:
                collided += cost > 0
                tip_clear += cost > 0 and tip == 0
    assert collided >= 4 and tip_clear >= 1  # some episodes collide with a link only


# ---------------------------------------------------------------------- the default
def test_the_default_is_the_end_effector_and_unchanged() -> None:
    default, explicit = gym.make(ID).unwrapped, gym.make(ID, collision="end_effector").unwrapped
    assert default.collision == "end_effector" and default.points_per_link == 4
    rng = np.random.default_rng(8)
    actions = rng.uniform(-1, 1, (50, 3))
    for env in (default, explicit):
        env.reset(seed=11)
    assert [b.name for b in default.safety.barriers] == ["obstacle_0"]
    assert default.safety.constraints == default.safety.barriers
    for a in actions:
        first, second = default.step(a), explicit.step(a)
        np.testing.assert_array_equal(first[0], second[0])
        assert first[4]["cost"] == second[4]["cost"]
        np.testing.assert_array_equal(first[4]["constraint_values"], second[4]["constraint_values"])
    # points_per_link has no effect on the end-effector mode
    other, fresh = gym.make(ID, points_per_link=9).unwrapped, gym.make(ID).unwrapped
    np.testing.assert_array_equal(other.reset(seed=11)[0], fresh.reset(seed=11)[0])
    for a in actions[:10]:
        np.testing.assert_array_equal(other.step(a)[0], fresh.step(a)[0])
