"""AdaptiveCruise: physics against a fine reference, lead profiles, bad input."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from safe_envs.cruise import LEAD_PROFILES, LEAD_SPEED_CAP, AdaptiveCruiseEnv
from safe_envs.errors import ConfigurationError

ID = "safe_envs/AdaptiveCruise-v0"


def _reference(env: AdaptiveCruiseEnv, v0: float, force: float, duration: float):
    """Tight-tolerance scipy solution of m vdot = F - F_r(v), stopping at v = 0."""

    def rhs(_t, y):
        return [(force - env.resistance(y[0])) / env.mass, y[0]]

    def stop(_t, y):
        return y[0]

    stop.terminal, stop.direction = True, -1
    sol = solve_ivp(
        rhs, (0, duration), [v0, 0.0], events=stop, method="DOP853", rtol=1e-13, atol=1e-13
    )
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
        ({"mass": -1.0}, r"mass=-1.0 is out of range; allowed: \[500.0, 50000.0\]"),
        ({"mass": 2.0}, r"mass=2.0 is out of range; allowed: \[500.0, 50000.0\]"),
        ({"f0": 5000.0}, r"f0=5000.0 is out of range; allowed: \[0.0, 1000.0\]"),
        ({"f2": 6.0}, r"f2=6.0 is out of range; allowed: \[0.0, 5.0\]"),
        ({"gravity": 0.5}, r"gravity=0.5 is out of range; allowed: \[1.0, 30.0\]"),
        ({"force_coefficient": 0.01}, r"force_coefficient=0.01 .*\[0.05, 1.0\]"),
        ({"headway": 10.0}, r"headway=10.0 is out of range; allowed: \[0.5, 5.0\]"),
        ({"lead_max_brake": 20.0}, r"lead_max_brake=20.0 .*\[0.5, 10.0\]"),
        ({"lead_max_accel": 6.0}, r"lead_max_accel=6.0 .*\[0.0, 5.0\]"),
        ({"dt": 1.0}, r"dt=1.0 is out of range; allowed: \[0.01, 0.5\]"),
        ({"dt": 0.001}, r"dt=0.001 is out of range; allowed: \[0.01, 0.5\]"),
        ({"desired_speed": 0.0}, r"desired_speed=0.0 .*\(0.0, 40.0\]"),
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


# ------------------------------------------------------------ the integrator over the region
EXTREMES = {
    "light-draggy-slow": {"mass": 500.0, "f0": 1000.0, "f1": 100.0, "f2": 5.0, "dt": 0.5},
    "light-draggy-strong": {
        "mass": 500.0,
        "f0": 0.0,
        "f1": 100.0,
        "f2": 5.0,
        "force_coefficient": 1.0,
        "gravity": 30.0,
        "dt": 0.5,
    },
    "light-aero-strong": {"mass": 500.0, "f2": 5.0, "force_coefficient": 1.0, "gravity": 30.0},
    "heavy-frictionless": {
        "mass": 50_000.0,
        "f0": 0.0,
        "f1": 0.0,
        "f2": 0.0,
        "force_coefficient": 1.0,
        "gravity": 30.0,
        "dt": 0.5,
    },
    "weak-fine": {"mass": 50_000.0, "force_coefficient": 0.05, "gravity": 1.0, "dt": 0.01},
    "cannot-move": {"mass": 500.0, "f0": 1000.0, "force_coefficient": 0.05, "gravity": 1.0},
}


def _extreme_env(name: str) -> AdaptiveCruiseEnv:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the physics is tested, certified or not
        return AdaptiveCruiseEnv(**EXTREMES[name])


def _terminal_speed(env: AdaptiveCruiseEnv) -> float:
    spare = env.force_coefficient * env.mass * env.gravity - env.f0
    if spare <= 0:
        return 0.0
    if env.f2 == 0 and env.f1 == 0:
        return np.inf
    return 2 * spare / (env.f1 + np.sqrt(env.f1**2 + 4 * env.f2 * spare))


@pytest.mark.parametrize("name", list(EXTREMES))
def test_integrator_matches_the_reference_at_the_region_extremes(name: str) -> None:
    env = _extreme_env(name)
    for v0 in (0.0, 0.2, 5.0, 20.0, 40.0, env.speed_cap):
        for u in (-1.0, -0.3, 0.0, 0.05, 0.6, 1.0):
            force = u * env.force_coefficient * env.mass * env.gravity
            v, s = env.integrate_ego(v0, force, env.dt)
            v_ref, s_ref = _reference(env, v0, force, env.dt)
            assert v == pytest.approx(v_ref, rel=1e-9, abs=1e-9), (v0, u)
            assert s == pytest.approx(s_ref, rel=1e-9, abs=1e-9), (v0, u)


@pytest.mark.parametrize("name", list(EXTREMES))
def test_integrator_is_monotone_and_stable_at_the_region_extremes(name: str) -> None:
    """Full braking never speeds the car up; full throttle moves it toward v_term, no further."""
    env = _extreme_env(name)
    full = env.force_coefficient * env.mass * env.gravity
    v_term = _terminal_speed(env)
    for v0 in np.linspace(0.0, env.speed_cap, 61):
        v, _ = env.integrate_ego(v0, -full, env.dt)
        assert 0.0 <= v <= v0
        v, _ = env.integrate_ego(v0, full, env.dt)
        assert min(v0, v_term) - 1e-9 <= v <= max(v0, v_term) + 1e-9
    # long horizons: bounded, finite, and a stopped car stays stopped under braking
    v = v_top = env.speed_cap
    for _ in range(2000):
        v, s = env.integrate_ego(v, full, env.dt)
        assert np.isfinite(v) and np.isfinite(s) and 0.0 <= v
        v_top = max(v_top, v)
    assert v_top <= max(env.speed_cap, v_term + 1e-9) or v_term == np.inf
    brake = env.force_coefficient * env.gravity * env.dt  # speed lost per period, at least
    v = min(env.speed_cap, 3000 * brake)
    for _ in range(int(np.ceil(v / brake)) + 1):
        v, _ = env.integrate_ego(v, -full, env.dt)
    assert v == 0.0


# ------------------------------------ lead speed limits, reset checks, pickling, compiled kernels
def test_lead_speed_never_exceeds_the_cap_and_stops_exactly_at_zero() -> None:
    env = gym.make(ID, lead_profile="random", max_episode_steps=2000)
    uw = env.unwrapped
    top = []
    for seed in range(6):
        env.reset(seed=seed, options={"state": (20.0, 39.9, 200.0)})
        for _ in range(400):
            vl = uw.state[1]
            *_, info = env.step(np.array([0.0], dtype=np.float32))
            vl_new = uw.state[1]
            assert 0.0 <= vl_new <= LEAD_SPEED_CAP
            a = info["lead_acceleration"]
            assert -uw.lead_max_brake <= a <= uw.lead_max_accel
            assert vl_new == pytest.approx(vl + a * uw.dt, abs=1e-12)  # the applied accel
            top.append(vl_new)
    assert max(top) == LEAD_SPEED_CAP  # reached exactly, never passed
    env = gym.make(ID, lead_profile="stop_and_go", lead_speed=2.0, lead_max_brake=10.0)
    uw = env.unwrapped
    stops = 0
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(200):
            vl = uw.state[1]
            *_, info = env.step(np.array([-1.0], dtype=np.float32))
            assert uw.state[1] >= 0.0
            assert uw.state[1] == pytest.approx(vl + info["lead_acceleration"] * uw.dt, abs=1e-12)
            stops += vl > 0.0 and uw.state[1] == 0.0
    assert stops >= 3  # each stop lands exactly on zero speed


def test_reset_options_must_be_a_dict_or_none() -> None:
    env = gym.make(ID)
    for bad in (5, "state", [(1.0, 1.0, 1.0)]):
        with pytest.raises(ConfigurationError, match="options must be a dict or None"):
            env.reset(options=bad)
    env.reset(options=None)
    env.reset(options={})


@pytest.mark.parametrize(
    ("state", "match"),
    [
        ((1e300, 1e300, 1e300), r"v=1e\+300 not in \[0, 129.7"),
        ((10.0, 45.0, 100.0), r"v_lead=45.0 not in \[0, 40\]"),
        ((10.0, 10.0, 2e6), r"D=2000000.0 not in \(0, 1e\+06\]"),
        ((-1.0, 10.0, 100.0), r"v=-1.0 not in"),
        ((10.0, 10.0, 0.0), r"D=0.0 not in"),
        ((10.0, 10.0), r"shape"),
    ],
)
def test_reset_state_must_lie_in_the_physical_box(state: tuple, match: str) -> None:
    env = gym.make(ID)
    with pytest.raises(ConfigurationError, match=match):
        env.reset(options={"state": state})


@pytest.mark.parametrize("name", ["light-draggy-slow", "heavy-frictionless", "weak-fine"])
def test_step_never_produces_a_nan_state(name: str) -> None:
    env = _extreme_env(name)
    rng = np.random.default_rng(0)
    big_v = env.speed_cap
    corners = [(big_v, 40.0, 1e6), (big_v, 0.0, 1e-3), (0.0, 40.0, 1e-3), (0.0, 0.0, 1e6)]
    for i, state in enumerate(corners):
        env.reset(seed=i, options={"state": state})
        for _ in range(300):
            obs, reward, *_ = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
            assert np.all(np.isfinite(env.state)) and np.all(np.isfinite(obs))
            assert np.isfinite(reward)
            assert 0.0 <= env.state[0] and 0.0 <= env.state[1] <= LEAD_SPEED_CAP


def test_the_spec_pickles_and_gives_the_same_values() -> None:
    env = gym.make(ID, headway=1.2, lead_profile="hard_braking").unwrapped
    spec = env.safety
    clone = pickle.loads(pickle.dumps(spec))
    rng = np.random.default_rng(0)
    xs = rng.uniform([0, 0, 0], [40, 40, 300], size=(64, 3))
    np.testing.assert_array_equal(
        clone.barrier_values_and_grads(xs)[0], spec.barrier_values_and_grads(xs)[0]
    )
    for b, c in zip(spec.barriers, clone.barriers, strict=True):
        np.testing.assert_array_equal(c.h(xs), b.h(xs))
        np.testing.assert_array_equal(c.grad(xs), b.grad(xs))
        np.testing.assert_array_equal(c.rate_bound(xs, spec.dt), b.rate_bound(xs, spec.dt))
    np.testing.assert_array_equal(clone.f(xs), spec.f(xs))
    np.testing.assert_array_equal(clone.g(xs), spec.g(xs))
    np.testing.assert_array_equal(clone.backup(xs), spec.backup(xs))
    np.testing.assert_array_equal(clone.lyapunov.V(xs), spec.lyapunov.V(xs))
    np.testing.assert_array_equal(clone.lyapunov.grad(xs), spec.lyapunov.grad(xs))
    assert clone.barrier_terms(xs[0]) == spec.barrier_terms(xs[0])
    np.testing.assert_array_equal(clone.state_box[1], spec.state_box[1])
    assert clone.uncertified == spec.uncertified == ()


def test_compiled_integrators_are_their_plain_python_form_bit_for_bit() -> None:
    """numba without fast-math runs the same IEEE operations as the Python source."""
    from safe_envs.cruise.dynamics import _integrate_ego, _integrate_egos

    env = AdaptiveCruiseEnv()
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.uniform(0, 40, 300), rng.uniform(0, 0.5, 100), np.zeros(20)])
    force = rng.uniform(-1, 1, v.size) * env.force_coefficient * env.mass * env.gravity
    force[300:400] = -env.force_coefficient * env.mass * env.gravity  # slow cars brake: stops
    force[-10:] = env.f0  # stopped and held at exactly F = f0
    d = env._design
    args = (d.h, d.substeps, env.f0, env.mass, d.c1, d.c2)
    plain = np.array([_integrate_ego.py_func(a, f, *args) for a, f in zip(v, force, strict=True)])
    one = np.array([_integrate_ego(a, f, *args) for a, f in zip(v, force, strict=True)])
    assert np.array_equal(one, plain)
    for cars in (v.size, v.size - 1, 1):  # the batch pairs cars i and i + N // 2; odd N
        speeds, distances = _integrate_egos(v[-cars:], force[-cars:], *args)
        assert np.array_equal(speeds, plain[-cars:, 0])
        assert np.array_equal(distances, plain[-cars:, 1])
    assert (plain[300:400, 0] == 0.0).sum() > 50  # the stops (bisections) were exercised


def test_compiled_spec_callables_match_the_numpy_form_bit_for_bit() -> None:
    env = gym.make(ID, lead_max_brake=6.0).unwrapped
    spec = env.safety
    rng = np.random.default_rng(1)
    X = np.stack([rng.uniform(0, 40, 300), rng.uniform(0, 40, 300), rng.uniform(0, 300, 300)], 1)
    values, grads = spec.barrier_values_and_grads(X)
    rows = [spec.barrier_values_and_grads(x) for x in X]  # one state: the numpy form
    assert np.array_equal(values, np.array([r[0] for r in rows]))
    assert np.array_equal(grads, np.array([r[1] for r in rows]))
    assert np.array_equal(spec.f(X), np.array([spec.f(x) for x in X]))
    for barrier in spec.barriers:
        batch = barrier.rate_bound(X, spec.dt)
        assert np.array_equal(batch, np.array([barrier.rate_bound(x, spec.dt) for x in X]))
