"""TorqueArmReach at every link count: analytic bounds against dense sampling, certified
defaults, refusals that say who refuses, and a shielded campaign counted from the true state.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401 - registers the envs
from safe_envs.errors import refusal_kind
from safe_envs.torque_arm import bounds
from safe_envs.torque_arm.dynamics import ArmDynamics
from safe_envs.torque_arm.env import TorqueArmReachEnv
from wrappers import CBFSafetyWrapper

ENV_ID = "safe_envs/TorqueArmReach-v0"

#: (n, mass model, gravity, armature low): random arms of every kind
ARMS = [
    (2, "point", 9.81, 0.0),
    (3, "rod", 0.0, 0.3),
    (4, "point", 0.0, 0.0),
    (5, "rod", 9.81, 0.5),
    (8, "point", 0.0, 0.1),
    (8, "rod", 9.81, 1.0),
]


def _random_arm(rng: np.random.Generator, n: int, model: str, gravity: float, arm_lo: float):
    a = rng.uniform(0.2, 1.5, n)
    m = rng.uniform(0.2, 3.0, n)
    return ArmDynamics(a, m, model, rng.uniform(0.0, 0.5), gravity, rng.uniform(arm_lo, 2.0, n))


def _draws(rng: np.random.Generator, n: int, count: int, speed: np.ndarray):
    q = rng.uniform(-math.pi, math.pi, (count, n))
    q[: count // 10] = rng.choice([0.0, math.pi], (count // 10, n))  # stretched and folded
    qd = rng.choice([-1.0, 1.0], (count, n)) * speed
    qd[::2] *= rng.uniform(0.0, 1.0, (count // 2, n))
    return q, qd


@pytest.mark.parametrize(("n", "model", "gravity", "arm_lo"), ARMS)
def test_every_analytic_bound_holds_on_dense_samples(n, model, gravity, arm_lo) -> None:
    rng = np.random.default_rng(n * 17 + int(gravity))
    dyn = _random_arm(rng, n, model, gravity, arm_lo)
    speed = rng.uniform(0.2, 1.5, n)
    q, qd = _draws(rng, n, 40_000, speed)
    mass = dyn.mass_matrix(q)
    inv = np.linalg.inv(mass)
    floor = bounds.inertia_floor(dyn)
    # 1. mass rows (exact: attained at q = 0)
    rows = bounds.mass_row_bound(dyn)
    assert np.all(np.abs(mass).sum(axis=2) <= rows * (1 + 1e-12))
    np.testing.assert_allclose(np.abs(dyn.mass_matrix(np.zeros(n))).sum(axis=1), rows)
    # 2. the inertia floor: M(q) >= M_F, elementwise bounds on M^-1
    for p in floor.inverses:
        floor_matrix = np.linalg.inv(p)
        assert np.linalg.eigvalsh(mass[:2000] - floor_matrix).min() >= -1e-9
    assert np.all(np.abs(inv) <= floor.elementwise * (1 + 1e-9))
    assert np.all(np.diagonal(inv, axis1=1, axis2=2) <= floor.diag * (1 + 1e-9))
    # 4. bias
    bias = bounds.bias_bound(dyn, speed)
    assert np.all(np.abs(dyn.bias(q, qd)) <= bias * (1 + 1e-12))
    # 3, 5. accelerations over a torque box
    tau = rng.uniform(1.0, 50.0, n)
    torque = rng.choice([-1.0, 1.0], q.shape) * tau
    torque[::3] *= rng.uniform(0.0, 1.0, torque[::3].shape)
    acc = dyn.acceleration(q, qd, torque)
    accel = bounds.acceleration_bound(dyn, floor, speed, tau)
    assert np.all(np.abs(acc) <= accel * (1 + 1e-9))
    # 6. jerk under the held torque (central differences along the flow)
    h = 1e-6
    ahead = dyn.acceleration(q + h * qd, qd + h * acc, torque)
    behind = dyn.acceleration(q - h * qd, qd - h * acc, torque)
    jerk = np.abs((ahead - behind) / (2 * h))
    assert np.all(jerk <= bounds.jerk_bound(dyn, floor, speed, accel) * (1 + 1e-6) + 1e-6)


def test_the_jerk_bound_grows_at_most_cubically_with_the_speeds() -> None:
    rng = np.random.default_rng(3)
    dyn = _random_arm(rng, 4, "rod", 9.81, 0.5)
    floor = bounds.inertia_floor(dyn)
    speed = rng.uniform(0.2, 1.0, 4)
    base = bounds.jerk_bound(
        dyn, floor, speed, bounds.acceleration_bound(dyn, floor, speed, np.full(4, 10.0))
    )
    for r in (1.5, 2.0, 4.0):
        faster = r * speed
        accel = bounds.acceleration_bound(dyn, floor, faster, np.full(4, 10.0))
        assert np.all(bounds.jerk_bound(dyn, floor, faster, accel) <= r**3 * base * (1 + 1e-12))


@pytest.mark.parametrize("n", range(2, 9))
def test_every_link_count_is_certified_at_its_defaults(n: int) -> None:
    env = gym.make(ENV_ID, n_links=n)
    env.reset(seed=0)
    base = env.unwrapped
    assert base.safety.uncertified == ()
    d = base.design
    assert 0 < d.action_bound <= 1
    np.testing.assert_array_equal(base.safety.action_high, np.full(n, d.action_bound))
    assert np.all(d.accel * d.dt <= 0.75 * d.speed)  # the box is what keeps it
    assert d.braking_deceleration > 0
    np.testing.assert_allclose(sum(base.link_lengths), 3.0)
    env.close()


def test_a_twenty_millisecond_period_at_three_links_is_certified() -> None:
    env = gym.make(ENV_ID, dt=0.02)
    env.reset(seed=0)
    d = env.unwrapped.design
    assert env.unwrapped.safety.uncertified == ()
    assert 0 < d.action_bound < 1
    assert np.all(d.accel * d.dt <= 0.75 * d.speed)
    env.close()


def test_the_three_link_defaults_are_the_one_metre_arm() -> None:
    env = TorqueArmReachEnv()
    assert env.link_lengths == (1.0, 1.0, 1.0)
    assert env.link_masses == (1.0, 1.0, 1.0)
    assert env.max_torque == (30.0, 20.0, 10.0)
    assert env.max_joint_speed == 0.5


@pytest.mark.parametrize(
    "kwargs",
    [
        {"collision": "end_effector"},
        {"torque_noise": 5.0},
        {"torque_noise": 0.5, "gravity": 9.81},
        {"max_torque": 0.5},
        {"barrier_gain": 50.0},
        {"dt": 0.05, "max_joint_speed": 0.01, "gravity": 20.0},
        {"obstacles": [(0.0, 0.0, 0.2)]},
        {"obstacles": [(0.3, 0.0, 0.05)], "points_per_link": 1},
    ],
)
def test_every_refusal_says_who_refuses(kwargs) -> None:
    env = TorqueArmReachEnv(**kwargs)
    reasons = env.uncertified
    assert reasons
    assert all(refusal_kind(r) in ("physics", "method") for r in reasons), reasons


def _tip_and_joints(q: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Joint positions from the base to the tip, by hand: ``(n + 1, 2)``."""
    points = [np.zeros(2)]
    angle = 0.0
    for qi, a in zip(q, lengths, strict=True):
        angle += qi
        points.append(points[-1] + a * np.array([math.cos(angle), math.sin(angle)]))
    return np.array(points)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = min(1.0, max(0.0, float((p - a) @ ab) / float(ab @ ab)))
    return float(np.hypot(*(a + t * ab - p)))


def _violations(state: np.ndarray, env) -> int:
    """Constraints broken at the true state, from this file's own kinematics."""
    n = env.n_links
    q, qd = state[:n], state[n:]
    joints = _tip_and_joints(q, np.asarray(env.link_lengths))
    bad = 0
    for (cx, cy), r in zip(env._obstacles.centers, env._obstacles.radii, strict=True):
        for i in range(n):
            if _segment_distance(np.array([cx, cy]), joints[i], joints[i + 1]) < r + env.clearance:
                bad += 1
    bad += int(np.sum(np.abs(qd) > env.max_joint_speed + 1e-9))
    bad += int(np.sum(np.abs(q[1:]) > env.joint_limit + 1e-9))
    return bad


@pytest.mark.parametrize("n", [2, 5, 8])
def test_a_shielded_adversarial_campaign_has_no_violation(n: int) -> None:
    """Random and obstacle-seeking actions through the shield: 0 violations, actions boxed."""
    env = CBFSafetyWrapper(gym.make(ENV_ID, n_links=n), shield="cbf")
    base = env.unwrapped
    rng = np.random.default_rng(n)
    violations = 0
    for episode in range(2):
        env.reset(seed=100 * n + episode)
        box = base.design.action_bound
        for t in range(60):
            if episode == 0:
                action = rng.uniform(-1.5, 1.5, n)
            else:  # toward the first obstacle: push every joint the way that closes in
                g = base.safety.barriers[0].grad(base.state)[n:]
                action = -np.sign(g) * 1.5 if np.any(g) else rng.uniform(-1.5, 1.5, n)
            _, _, _, _, info = env.step(action.astype(np.float32))
            applied = np.asarray(info["torque"]) / np.asarray(base.max_torque)
            assert np.all(np.abs(applied) <= box + 1e-9), (t, applied, box)
            violations += _violations(base.state, base)
    env.close()
    assert violations == 0
