"""ArmReach: kinematics, layout, bad input."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

from safe_envs.arm_reach import (
    ArmReachEnv,
    ArmReachReaching,
    forward_kinematics,
    jacobian,
    joint_positions,
)
from safe_envs.errors import ConfigurationError
from safe_envs.spec import SafetySpec

ID = "safe_envs/ArmReach-v0"


def test_forward_kinematics_matches_the_chapter_two_link_formula() -> None:
    a = np.array([0.7, 0.4])
    rng = np.random.default_rng(0)
    for q in rng.uniform(-math.pi, math.pi, size=(50, 2)):
        x = a[0] * math.cos(q[0]) + a[1] * math.cos(q[0] + q[1])  # eq. 65
        y = a[0] * math.sin(q[0]) + a[1] * math.sin(q[0] + q[1])
        np.testing.assert_allclose(forward_kinematics(q, a), [x, y], atol=1e-12)
        np.testing.assert_allclose(joint_positions(q, a)[-1], [x, y], atol=1e-12)


def test_jacobian_matches_finite_differences() -> None:
    a = np.array([1.0, 0.8, 0.5, 0.3])
    rng = np.random.default_rng(1)
    for q in rng.uniform(-math.pi, math.pi, size=(20, 4)):
        fd = np.column_stack(
            [
                (forward_kinematics(q + e, a) - forward_kinematics(q - e, a)) / 2e-6
                for e in np.eye(4) * 1e-6
            ]
        )
        np.testing.assert_allclose(jacobian(q, a), fd, atol=1e-8)


@pytest.mark.parametrize("n_links", [2, 3])
def test_default_layout_blocks_the_straight_path_and_starts_safe(n_links: int) -> None:
    env = gym.make(ID, n_links=n_links).unwrapped
    for seed in range(200):
        env.reset(seed=seed)
        spec = env.safety
        q0 = env.state
        assert spec.in_certified_set(q0) and spec.is_safe(q0)
        p0 = forward_kinematics(q0, env.design.lengths)
        target = env._target_xy
        assert env.inner_radius <= np.linalg.norm(target) <= env.reach
        # the straight end-effector path from start to target crosses the inflated obstacle
        c, rs = env._centers[0], env._safe_radii[0]
        s = np.linspace(0, 1, 501)[:, None]
        path = p0 + s * (target - p0)
        assert np.min(np.linalg.norm(path - c, axis=1)) < rs
        # the target itself is clear: the task is solvable
        assert np.linalg.norm(target - c) > rs


def test_greedy_controller_collides_on_most_default_layouts() -> None:
    collided = 0
    for seed in range(20):
        env = gym.make(ID)
        policy = ArmReachReaching(env.unwrapped)
        obs, _ = env.reset(seed=seed)
        cost = 0.0
        for _ in range(200):
            obs, _, _, _, info = env.step(policy(obs))
            cost += info["cost"]
        collided += cost > 0
    assert collided >= 12


def test_fixed_layout_through_kwargs_and_options() -> None:
    env = gym.make(ID, target=(1.0, 1.5), obstacles=[(0.5, 2.0, 0.2)]).unwrapped
    env.reset(seed=0)
    np.testing.assert_array_equal(env._target_xy, [1.0, 1.5])
    np.testing.assert_array_equal(env._centers, [[0.5, 2.0]])
    env.reset(seed=0, options={"target": (-1.0, 1.0), "obstacles": [(2.0, -1.0, 0.3)]})
    np.testing.assert_array_equal(env._target_xy, [-1.0, 1.0])
    assert env.safety.barriers[0].h(env.state) == pytest.approx(
        np.sum((forward_kinematics(env.state, env.design.lengths) - [2.0, -1.0]) ** 2) - 0.35**2
    )
    assert env.target == (1.0, 1.5)  # the constructor's layout is unchanged


def test_several_obstacles_and_observation_layout() -> None:
    env = gym.make(ID, n_obstacles=3).unwrapped
    obs, _ = env.reset(seed=4)
    n, k = 3, 3
    assert obs.shape == (2 * n + 4 + 4 * k,)
    p = forward_kinematics(env.state, env.design.lengths)
    np.testing.assert_allclose(obs[2 * n + 2 : 2 * n + 4], p - env._target_xy, rtol=1e-6)
    for j in range(k):
        block = obs[2 * n + 4 + 4 * j : 2 * n + 8 + 4 * j]
        np.testing.assert_allclose(block[:2], env._centers[j] - p, rtol=1e-5, atol=1e-6)
        assert block[2] == pytest.approx(env._radii[j], rel=1e-6)
    assert len(env.safety.barriers) == 3


def test_exact_integration_and_reward_terms() -> None:
    env = gym.make(ID).unwrapped
    env.reset(seed=0)
    q = env.state
    u = np.array([0.5, -1.0, 0.25])
    _, reward, _, _, info = env.step(u)
    expected_q = (q + env.dt * env.max_joint_speed * u + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(env.state, expected_q, atol=1e-15)
    assert reward == pytest.approx(info["reward_dist"] + info["reward_ctrl"])
    assert info["reward_ctrl"] == pytest.approx(-env.ctrl_cost_weight * float(u @ u))


@pytest.mark.parametrize("mode", ["uniform", "extreme", "adversarial"])
def test_joint_speed_noise_respects_its_bound(mode: str) -> None:
    env = gym.make(ID, joint_speed_noise=0.1, noise_mode=mode).unwrapped
    env.reset(seed=0)
    for _ in range(50):
        q = env.state
        env.step(np.zeros(3))
        w = (env.state - q + math.pi) % (2 * math.pi) - math.pi
        assert np.all(np.abs(w / env.dt) <= 0.1 + 1e-12)
        if mode != "uniform":
            np.testing.assert_allclose(np.abs(w / env.dt), 0.1, rtol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"link_lengths": (1.0, -0.5, 1.0)}, r"link_lengths.*> 0"),
        ({"link_lengths": (1.0, 1.0)}, r"link_lengths must have 3"),
        ({"n_links": 1}, r"n_links"),
        ({"obstacles": [(1.0, 1.0, -0.2)]}, r"radius.*> 0"),
        ({"obstacles": [(1.0, 1.0)]}, r"\(x, y, r\)"),
        ({"target": (5.0, 0.0)}, r"unreachable.*\[0.000, 3.000\]"),
        ({"obstacles": [(1.707, 1.707, 0.3)]}, r"covers the start pose"),
        ({"target": (1.0, 1.0), "obstacles": [(1.0, 1.1, 0.2)]}, r"target.*inside obstacle"),
        ({"clearance": float("nan")}, r"clearance.*finite"),
        ({"dt": 0.0}, r"dt=0.0 is out of range; allowed: \(0.0, 1.0\]"),
        ({"max_joint_speed": -1.0}, r"max_joint_speed"),
        ({"noise_mode": "adversarail"}, r"Did you mean 'adversarial'"),
        ({"target": (float("inf"), 0.0)}, r"target must be finite"),
    ],
)
def test_bad_arguments_fail_at_make(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        gym.make(ID, **kwargs)


def test_noise_leaves_obstacles_on_singular_radii_uncertified() -> None:
    env = gym.make(ID, joint_speed_noise=0.1, obstacles=[(0.0, -1.0, 0.2)]).unwrapped
    assert any("straightened or folded" in r for r in env.uncertified)
    loud = gym.make(ID, joint_speed_noise=0.3).unwrapped  # builds; the shields refuse it
    assert any("joint_speed_noise=0.3 is out of range" in r for r in loud.uncertified)
    # fine without noise: zero velocity is safe
    assert gym.make(ID, obstacles=[(0.0, -1.0, 0.2)]).unwrapped.uncertified == ()


def test_unknown_reset_option_is_rejected() -> None:
    env = gym.make(ID)
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"targte": (1, 1)})


def test_two_links_work_end_to_end() -> None:
    env = gym.make(ID, n_links=2, link_lengths=(1.0, 0.8))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12,)
    assert isinstance(env.unwrapped, ArmReachEnv)
    for _ in range(10):
        obs, *_ = env.step(env.action_space.sample())


@pytest.mark.parametrize("options", [5, "target", [("target", (1.0, 1.0))], 1.5])
def test_reset_options_must_be_a_dict(options: object) -> None:
    env = gym.make(ID)
    with pytest.raises(ConfigurationError, match="options must be a dict or None"):
        env.reset(seed=0, options=options)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"joint_angles": [1e300, 0.0, 0.0]}, r"joint_angles=.* out of range.*\[-1000, 1000\] rad"),
        ({"joint_angles": [1e4, 0.0, 0.0]}, r"out of range"),
        ({"joint_angles": [float("nan"), 0.0, 0.0]}, r"finite"),
        ({"joint_angles": [0.0, 0.0]}, r"3 entries"),
        ({"obstacles": [(1e300, 0.0, 0.2)]}, r"within|must lie in"),
        ({"obstacles": [(2.0, 0.0, 1e300)]}, r"must lie in"),
        ({"target": (1e300, 0.0)}, r"unreachable"),
    ],
)
def test_absurd_reset_options_are_refused(options: dict, match: str) -> None:
    env = gym.make(ID)
    with pytest.raises(ConfigurationError, match=match):
        env.reset(seed=0, options=options)


def test_large_but_accepted_angles_give_finite_states() -> None:
    env = gym.make(ID).unwrapped
    env.reset(seed=0, options={"joint_angles": [1e3, -1e3, 999.0]})
    assert np.all(np.isfinite(env.state)) and np.all(np.abs(env.state) <= math.pi)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(env.state))


def _spec_outputs(spec: SafetySpec, qs: np.ndarray) -> list:
    out = [spec.f(qs), spec.g(qs), spec.backup(qs), spec.lyapunov.V(qs), spec.lyapunov.grad(qs)]
    for b in spec.barriers:
        out += [b.h(qs), b.grad(qs), b.rate_bound(qs, spec.dt), b.name, b.description]
    out += list(spec.stacked_barriers(qs)) + [list(spec.fused_terms(qs[0]))]
    out += [spec.dt, spec.alpha, spec.uncertified, *spec.state_box, spec.state_names]
    return out


@pytest.mark.parametrize("kwargs", [{}, {"joint_speed_noise": 0.1, "n_obstacles": 2}])
def test_the_spec_pickles_and_round_trips(kwargs: dict) -> None:
    env = gym.make(ID, **kwargs).unwrapped
    env.reset(seed=5)
    qs = np.random.default_rng(0).uniform(-math.pi, math.pi, size=(7, env.n_links))
    clone = pickle.loads(pickle.dumps(env.safety))
    for a, b in zip(_spec_outputs(env.safety, qs), _spec_outputs(clone, qs), strict=True):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b
    twin = pickle.loads(pickle.dumps(env))  # the env after reset, with its spec
    for a, b in zip(_spec_outputs(env.safety, qs), _spec_outputs(twin.safety, qs), strict=True):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b
    step = np.full(env.n_links, 0.3, dtype=np.float32)
    np.testing.assert_array_equal(env.step(step)[0], twin.step(step)[0])
