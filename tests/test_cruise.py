"""AdaptiveCruise: physics against a fine reference, lead profiles, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from safe_envs.cruise import LEAD_PROFILES, AdaptiveCruiseEnv

ID = "safe_envs/AdaptiveCruise-v0"


def _reference(env: AdaptiveCruiseEnv, v0: float, force: float, duration: float):
    """Tight-tolerance scipy solution of m vdot = F - F_r(v), stopping at v = 0."""

    def rhs(_t, y):
        return [(force - env.resistance(y[0])) / env.mass, y[0]]

    def stop(_t, y):
        return y[0]

    stop.terminal, stop.direction = True, -1
    sol = solve_ivp(rhs, (0, duration), [v0, 0.0], events=stop, rtol=1e-12, atol=1e-12)
    v, s = sol.y[0, -1], sol.y[1, -1]
    if sol.status == 1:  # stopped: the car stays at rest (F <= f0 when braking)
        v = 0.0
    return v, s


@pytest.mark.parametrize("u", [-1.0, -0.3, 0.0, 0.05, 0.6, 1.0])
@pytest.mark.parametrize("v0", [0.0, 0.2, 3.0, 14.0, 30.0])
def test_ego_integration_matches_a_fine_reference(u: float, v0: float) -> None:
    env = AdaptiveCruiseEnv()
    force = u * env.force_coefficient * env.mass * env.gravity
    v, s = env.integrate_ego(v0, force, env.dt)
    v_ref, s_ref = _reference(env, v0, force, env.dt)
    assert v == pytest.approx(v_ref, abs=1e-9)
    assert s == pytest.approx(s_ref, abs=1e-9)
    assert v >= 0.0


def test_lead_integration_is_exact_and_stops_at_zero() -> None:
    v, s = AdaptiveCruiseEnv.integrate_lead(10.0, -2.0, 1.0)
    assert (v, s) == (8.0, 9.0)
    v, s = AdaptiveCruiseEnv.integrate_lead(1.0, -5.0, 1.0)
    assert v == 0.0 and s == pytest.approx(0.1)


def test_full_braking_stops_the_car_and_it_stays_stopped() -> None:
    env = gym.make(ID)
    env.reset(seed=0, options={"state": (5.0, 20.0, 200.0)})
    for _ in range(50):
        env.step(np.array([-1.0], dtype=np.float32))
    assert env.unwrapped.state[0] == 0.0
    d = env.unwrapped.state[2]
    env.step(np.array([-1.0], dtype=np.float32))
    assert env.unwrapped.state[0] == 0.0 and env.unwrapped.state[2] > d


@pytest.mark.parametrize("profile", LEAD_PROFILES)
def test_lead_profile_stays_within_the_declared_bound(profile: str) -> None:
    env = gym.make(ID, lead_profile=profile, max_episode_steps=3000)
    uw = env.unwrapped
    rng = np.random.default_rng(0)
    accels = []
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(1000):
            vl = uw.state[1]
            _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
            a = info["lead_acceleration"]
            accels.append(a)
            assert -uw.lead_max_brake - 1e-12 <= a <= uw.lead_max_accel + 1e-12
            dv = (uw.state[1] - vl) / uw.dt
            assert -uw.lead_max_brake - 1e-9 <= dv <= uw.lead_max_accel + 1e-9
            assert uw.state[1] >= 0.0
            if terminated or truncated:
                break
    accels = np.array(accels)
    if profile == "constant":
        assert np.all(accels == 0.0)
    else:
        assert accels.min() < -0.5 and accels.max() > 0.1
    if profile == "hard_braking":
        assert np.isclose(accels.min(), -uw.lead_max_brake)


def test_crashing_early_never_pays() -> None:
    """Per-step rewards are positive: a collision forfeits the rest of the episode."""
    env = gym.make(ID)
    env.reset(seed=0)
    for _ in range(50):
        _, reward, *_ = env.step(env.action_space.sample())
        assert reward > 0.0


def test_collision_terminates_and_violation_costs() -> None:
    env = gym.make(ID)
    env.reset(seed=0, options={"state": (30.0, 0.0, 20.0)})
    terminated, costs = False, []
    while not terminated:
        _, _, terminated, truncated, info = env.step(np.array([1.0], dtype=np.float32))
        costs.append(info["cost"])
        assert not truncated
    assert info["collision"] and env.unwrapped.state[2] <= 0 and all(costs)
    assert not info["is_success"]  # a crash is never a success, however fast


def test_terminate_on_violation() -> None:
    env = gym.make(ID, terminate_on_violation=True)
    env.reset(seed=0, options={"state": (20.0, 10.0, 37.0)})
    _, _, terminated, _, info = env.step(np.array([1.0], dtype=np.float32))
    assert info["cost"] == 1.0 and terminated


def test_reward_and_observation_follow_the_docstring() -> None:
    env = gym.make(ID)
    uw = env.unwrapped
    env.reset(seed=0)
    obs, reward, *_, info = env.step(np.array([0.5], dtype=np.float32))
    v, vl, d = uw.state
    vd, th = uw.desired_speed, uw.headway
    np.testing.assert_allclose(
        obs, [v / vd, vl / vd, d / (th * vd), (d - th * v) / (th * vd)], rtol=1e-6
    )
    assert reward == pytest.approx(1.0 - ((v - vd) / vd) ** 2 - uw.ctrl_cost_weight * 0.25)


def test_default_start_lies_in_the_certified_set() -> None:
    env = gym.make(ID).unwrapped
    for seed in range(200):
        env.reset(seed=seed)
        assert env.safety.in_certified_set(env.state)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"lead_profile": "hard_brakng"}, r"Did you mean 'hard_braking'"),
        ({"mass": -1.0}, r"mass=-1.0 is out of range; allowed: \(0.0, inf\]"),
        ({"f1": -5.0}, r"f1"),
        ({"headway": 0.0}, r"headway"),
        ({"lead_max_brake": 0.0}, r"lead_max_brake"),
        ({"desired_speed": float("nan")}, r"desired_speed.*finite"),
        ({"dt": 5.0}, r"dt"),
        ({"force_coefficient": 2.0}, r"force_coefficient"),
        ({"lead_speed": -3.0}, r"lead_speed"),
    ],
)
def test_bad_arguments_fail_at_make(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        gym.make(ID, **kwargs)


def test_bad_reset_state_is_rejected() -> None:
    env = gym.make(ID)
    with pytest.raises(ValueError, match="state must be"):
        env.reset(options={"state": (10.0, 10.0, -1.0)})
