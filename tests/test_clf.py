"""CLFs, Sontag's formula, the CLF-CBF QP and the nominal controllers (chapter 9.3.3-9.3.5)."""

from __future__ import annotations

import cvxpy as cp
import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401
from eval.examples import (
    THREE_LINK_LAYOUT,
    clf_control,
    example_9_3_drift,
    feedback_linearisation,
)
from safe_envs.arm_reach import (
    ArmReachInverseKinematics,
    ArmReachReaching,
    forward_kinematics,
    two_link_ik,
)
from wrappers import (
    CBFSafetyWrapper,
    CLFCBFController,
    CLFController,
    clf_terms,
    make_shield,
    sontag,
)

ARM, ACC = "safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"


def test_example_9_3_clf_control_is_the_chapter_formula() -> None:
    for x in np.linspace(-4, 4, 401):
        expected = -2 * x + x**3 - x * np.sqrt((2 - x**2) ** 2 + 1)
        assert clf_control(x) == pytest.approx(expected, abs=1e-9)


def test_example_9_3_clf_uses_less_control_for_large_x_and_both_stabilise() -> None:
    for x in np.concatenate([np.linspace(-5, -2, 100), np.linspace(2, 5, 100)]):
        assert abs(clf_control(x)) < abs(feedback_linearisation(x))
    for u in (feedback_linearisation, clf_control):
        for x0 in np.linspace(-3, 3, 13):
            x, dt = x0, 1e-3
            for _ in range(10_000):  # 10 s, explicit Euler is enough here
                x += dt * (example_9_3_drift(x) + u(x))
            assert abs(x) < 1e-3


@pytest.mark.parametrize("env_id", [ARM, ACC])
def test_sontag_satisfies_the_clf_decrease_condition_on_a_dense_sample(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    spec = env.unwrapped.safety
    clf = spec.lyapunov
    rng = np.random.default_rng(0)
    x0 = env.unwrapped.state
    for x in x0 + rng.normal(size=(5000,) + x0.shape) * np.maximum(1.0, np.abs(x0)):
        v, lf, lg = clf_terms(spec.f, spec.g, clf, x)
        u = sontag(lf, lg)
        vdot = lf + lg @ u
        if np.any(lg != 0):
            assert vdot == pytest.approx(-np.sqrt(lf**2 + (lg @ lg) ** 2), rel=1e-9, abs=1e-12)
            assert vdot < 0
        else:
            np.testing.assert_array_equal(u, 0.0)


def test_sontag_multi_input_matches_the_scalar_formula() -> None:
    rng = np.random.default_rng(1)
    for a, b in rng.normal(size=(200, 2)):
        u = sontag(a, np.array([b]))[0]
        assert u == pytest.approx(-(a + np.sqrt(a**2 + b**4)) / b)


def test_lyapunov_gradients_match_finite_differences() -> None:
    for env_id in (ARM, ACC):
        env = gym.make(env_id)
        env.reset(seed=2)
        clf = env.unwrapped.safety.lyapunov
        x0 = env.unwrapped.state
        for x in x0 + np.random.default_rng(3).normal(size=(20,) + x0.shape):
            fd = [(clf.V(x + e) - clf.V(x - e)) / 2e-6 for e in np.eye(len(x)) * 1e-6]
            np.testing.assert_allclose(clf.grad(x), fd, rtol=1e-5, atol=1e-6)


def test_two_link_inverse_kinematics_reaches_every_reachable_target() -> None:
    a = np.array([1.0, 0.7])
    rng = np.random.default_rng(4)
    for q in rng.uniform(-np.pi, np.pi, size=(500, 2)):
        target = forward_kinematics(q, a)
        np.testing.assert_allclose(
            forward_kinematics(two_link_ik(target, *a), a), target, atol=1e-9
        )


def test_problem_3_controller_reaches_the_target() -> None:
    env = gym.make(ARM, n_links=2, link_lengths=(1.0, 0.8))
    policy = ArmReachInverseKinematics(env.unwrapped)
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        for _ in range(200):
            obs, _, _, _, info = env.step(policy(obs))
        assert info["distance"] < 0.01
    with pytest.raises(ValueError, match="2-link controller"):
        ArmReachInverseKinematics(gym.make(ARM).unwrapped)


def _three_link(shielded: bool, steps: int = 200):
    env = gym.make(ARM, reset_noise_scale=0.0, max_episode_steps=steps, **THREE_LINK_LAYOUT)
    if shielded:
        env = CBFSafetyWrapper(env)
    policy = ArmReachReaching(env.unwrapped)
    obs, _ = env.reset(seed=0)
    violations, reached = 0, None
    for t in range(steps):
        obs, _, _, _, info = env.step(policy(obs))
        violations += info["cost"] > 0
        if reached is None and info["is_success"]:
            reached = t + 1
    return violations, reached, info["distance"]


def test_three_link_collides_alone_and_reaches_the_target_behind_the_filter() -> None:
    """Figure 9.8: the target within 0.1 m in at most 5 s (100 steps), no collision."""
    violations, _, _ = _three_link(shielded=False)
    assert violations > 0
    violations, reached, final = _three_link(shielded=True)
    assert violations == 0 and reached is not None and reached <= 100 and final < 0.1


def _cruise(state, steps, **env_kwargs):
    env = gym.make(ACC, max_episode_steps=steps, **env_kwargs)
    base = env.unwrapped
    env.reset(seed=0, options={"state": state})
    scale = base.force_coefficient * base.mass * base.gravity
    ff = lambda x: np.array([base.resistance(x[0]) / scale])  # noqa: E731
    controller = CLFCBFController(base.safety, feedforward=ff, alpha=10.0)
    out = []
    for _ in range(steps):
        res = controller.filter(base.state, ff(base.state))
        assert res.fallback is None and res.feasible
        _, _, _, _, info = env.step(res.action)
        out.append((*base.state, info["cost"], res.relaxation))
    return np.array(out), base


def test_cruise_clf_cbf_tracks_the_desired_speed_when_unobstructed() -> None:
    data, base = _cruise((15.0, 30.0, 200.0), 600, lead_speed=30.0)
    assert abs(data[-1, 0] - base.desired_speed) < 0.05
    assert data[:, 3].sum() == 0


def test_cruise_clf_cbf_settles_at_the_time_headway_without_violations() -> None:
    data, base = _cruise((18.0, 14.0, 150.0), 700)
    v, d, cost, delta = data[:, 0], data[:, 2], data[:, 3], data[:, 4]
    assert v.max() > 22.0  # accelerates toward v_d while the lead is far
    assert abs(v[-1] - base.lead_speed) < 0.05
    assert abs(d[-1] / v[-1] - base.headway) < 0.15  # converges to T_h (robust buffer: ~0.1 s)
    assert cost.sum() == 0
    assert delta[-1] > 1.0  # CLF (v_d) and CBF (the lead) conflict: the relaxation absorbs it


def test_clf_cbf_qp_is_the_relaxed_optimum() -> None:
    """Against cvxpy: min 1/2 H (u - u_ref)^2 + p/2 delta^2 with the CLF row relaxed."""
    env = gym.make(ACC)
    base = env.unwrapped
    spec = base.safety
    p = 10.0
    controller = CLFCBFController(spec, relaxation_penalty=p, weight=2.0)
    rng = np.random.default_rng(5)
    for _ in range(100):
        v, vl = rng.uniform(5, 30, 2)
        x = np.array([v, vl, base.minimum_safe_gap(v, vl) + rng.uniform(0, 40)])
        u_ref = rng.uniform(-1, 1, 1)
        res = controller.filter(x, u_ref)
        V, lf, lg = clf_terms(spec.f, spec.g, spec.lyapunov, x)
        u, d = cp.Variable(1), cp.Variable()
        cons = [lf + lg @ u - d <= -V, res.G @ u <= res.b, u >= -1, u <= 1, d >= 0]
        cp.Problem(cp.Minimize(0.5 * 2.0 * cp.sum_squares(u - u_ref) + 0.5 * p * d**2), cons).solve(
            solver=cp.CLARABEL
        )
        np.testing.assert_allclose(res.action, u.value, atol=1e-5)
        assert res.relaxation == pytest.approx(max(float(d.value), 0.0), abs=1e-4)
        assert res.lyapunov == pytest.approx(V)


def test_clf_cbf_falls_back_when_the_cbf_rows_are_infeasible() -> None:
    spec = gym.make(ACC).unwrapped.safety
    res = CLFCBFController(spec).filter(np.array([30.0, 0.0, 60.0]), np.zeros(1))
    assert res.fallback == "infeasible" and not res.feasible
    np.testing.assert_array_equal(res.action, [-1.0])


def test_clf_controller_ignores_safety_and_cbf_shield_by_name() -> None:
    env = gym.make(ACC)
    env.reset(seed=0, options={"state": (20.0, 14.0, 30.0)})
    spec = env.unwrapped.safety
    x = env.unwrapped.state
    assert CLFController(spec).act(x)[0] > 0  # wants v_d = 24 even though the gap is short
    assert CLFCBFController(spec).act(x)[0] < 0  # the CBF brakes
    shield = make_shield("clf_cbf", spec)
    assert shield.filter(x, np.ones(1)).action[0] < 1.0
    wrapped = CBFSafetyWrapper(gym.make(ACC), shield="clf_cbf", alpha=5.0)
    wrapped.reset(seed=0)
    *_, info = wrapped.step(np.ones(1, dtype=np.float32))
    assert "intervened" in info["shield"]


def test_clf_cbf_needs_a_clf() -> None:
    from tests.toy import toy_spec

    with pytest.raises(ValueError, match="needs a CLF"):
        CLFCBFController(toy_spec())
    with pytest.raises(ValueError, match="weight must be"):
        CLFCBFController(gym.make(ACC).unwrapped.safety, weight=-1.0)
