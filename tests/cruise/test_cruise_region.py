"""AdaptiveCruise's certified parameter region: the construction-time certificate, tried hard.

The constructor accepts a configuration only if conditions (H) and (B) of the class
docstring hold on ``[0, V]``; the claim is that then, at every state of the certified set
``S = {h >= 0, h_brake >= 0}`` inside the spec's ``state_box`` (and at any larger gap),
full braking meets both robust, sampled-data barrier conditions. These tests look for a
counterexample at the region's edges and at random draws across it, and check that just
outside the region a counterexample exists (the conditions are also necessary).
"""

from __future__ import annotations

import re
import warnings

import gymnasium as gym
import numpy as np
import pytest

from safe_envs.cruise import (
    GAP_CAP,
    LEAD_PROFILES,
    LEAD_SPEED_CAP,
    PARAMETER_RANGES,
    AdaptiveCruiseEnv,
)
from safe_envs.cruise.barriers import cruise_rate_bounds
from safe_envs.cruise.env import _defaults
from safe_envs.cruise.params import _plant
from safe_envs.cruise.region import max_certified_dt
from safe_envs.errors import ConfigurationError, UncertifiedConfigurationError, refusal_kind
from tests.test_certification import _condition_rows
from wrappers import CBFSafetyWrapper

ID = "safe_envs/AdaptiveCruise-v0"
EDGES = AdaptiveCruiseEnv.certified_edges()


def _hard_states(env: AdaptiveCruiseEnv, rng: np.random.Generator, n: int) -> np.ndarray:
    """States of ``S`` in the state box, concentrated where the conditions bind."""
    low, high = env.safety.state_box
    big_v = high[0]
    a, b, th = env._design.plant.a, env._design.plant.b, env.headway
    # uniform over the box (mostly slack)
    box = rng.uniform(low, high, size=(n, 3))
    # on and just above the boundary of S, at random (v, v_lead)
    v, vl = rng.uniform(0, big_v, n), rng.uniform(0, LEAD_SPEED_CAP, n)
    d_min = np.maximum(th * v, th * v + v * v / (2 * a) - vl * vl / (2 * b))
    shell = np.column_stack([v, vl, d_min + rng.exponential(0.5, n) * (rng.random(n) < 0.7)])
    # the worst states of the derivation: v_lead = 0, h_brake = 0, on a fine speed grid
    vg = np.concatenate([np.linspace(0, big_v, 4001), np.linspace(0, min(big_v, 4 * a), 2001)])
    worst = np.column_stack([vg, 0 * vg, th * vg + vg * vg / (2 * a)])
    return np.concatenate([box, shell, worst])


def _backup_slack(env: AdaptiveCruiseEnv, xs: np.ndarray) -> np.ndarray:
    """Per state of ``S``: the smaller slack of the two rows under full braking (m/s)."""
    spec = env.safety
    values, _ = spec.barrier_values_and_grads(xs)
    xs = xs[np.all(values >= 0, axis=-1)]
    lg, rhs = _condition_rows(spec, xs)
    lhs = np.einsum("Nkm,Nm->Nk", lg, spec.backup(xs))
    return (lhs - rhs).min(axis=-1)


def _assert_certified_on_dense_samples(kwargs: dict, seed: int, n: int = 60_000) -> None:
    env = gym.make(ID, **kwargs).unwrapped
    assert env.safety.certified and env.safety.state_box is not None
    slack = _backup_slack(env, _hard_states(env, np.random.default_rng(seed), n))
    assert slack.size > n
    # u = -1 maximises both rows at once, so this is the LP's feasibility too
    assert slack.min() >= -1e-9 * (1 + env.safety.state_box[1][2]), (kwargs, slack.min())


@pytest.mark.parametrize("kwargs", EDGES, ids=[f"edge{i}" for i in range(len(EDGES))])
def test_certified_edges_hold_on_dense_samples(kwargs: dict) -> None:
    _assert_certified_on_dense_samples(kwargs, seed=0)


@pytest.mark.parametrize("seed", range(12))
def test_random_certified_draws_hold_on_dense_samples(seed: int) -> None:
    kwargs = AdaptiveCruiseEnv.sample_certified_kwargs(np.random.default_rng(seed))
    _assert_certified_on_dense_samples(kwargs, seed=seed, n=30_000)


@pytest.mark.parametrize("kwargs", EDGES, ids=[f"edge{i}" for i in range(len(EDGES))])
def test_just_outside_the_region_a_state_has_no_feasible_action(kwargs: dict) -> None:
    """The conditions are necessary too: 3% past the certified ``dt`` some state of ``S`` has
    no admissible action (full braking is the best action for both rows)."""
    dt_max = max_certified_dt(_plant({**_defaults(), **kwargs}))
    assert dt_max is not None
    if dt_max * 1.03 > PARAMETER_RANGES["dt"][1]:
        pytest.skip("certified up to the largest accepted dt")
    env = gym.make(ID, **{**kwargs, "dt": dt_max * 1.03}).unwrapped
    assert not env.safety.certified
    slack = _backup_slack(env, _hard_states(env, np.random.default_rng(1), 20_000))
    assert slack.min() < 0.0


def test_outside_the_region_builds_and_the_shield_refuses_naming_the_parameters() -> None:
    edge = {"headway": 0.6, "lead_max_brake": 9.0, "dt": 0.5}
    env = gym.make(ID, **edge).unwrapped  # the env builds; the shield decides
    assert env.safety.uncertified and not env.safety.certified
    assert env.uncertified == env.safety.uncertified
    assert refusal_kind(env.uncertified[0]) == "method"
    with pytest.raises(UncertifiedConfigurationError) as info:
        CBFSafetyWrapper(gym.make(ID, **edge))
    msg = str(info.value)
    assert "dt=0.5 s exceeds the certified 0.05" in msg
    for part in ("headway=0.6 s", "lead_max_brake=9.0 m/s^2", "force_coefficient=0.3", "mass="):
        assert part in msg
    assert "allow_uncertified=True" in msg
    # no control period at all: the reason says what headway would do
    (reason,) = gym.make(ID, headway=0.5, dt=0.01).unwrapped.uncertified
    assert re.search(r"no dt >= 0.01 s certifies.*headway", reason)


def test_an_uncertified_env_pickles_without_warning() -> None:
    import pickle

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(ID, headway=0.6, dt=0.5).unwrapped
        clone = pickle.loads(pickle.dumps(env))
        spec = pickle.loads(pickle.dumps(env.safety))
    assert clone.safety.uncertified == env.safety.uncertified == spec.uncertified


def test_sample_certified_kwargs_spans_the_region() -> None:
    rng = np.random.default_rng(0)
    draws = [AdaptiveCruiseEnv.sample_certified_kwargs(rng) for _ in range(150)]
    assert AdaptiveCruiseEnv.sample_certified_kwargs(np.random.default_rng(5)) == (
        AdaptiveCruiseEnv.sample_certified_kwargs(np.random.default_rng(5))
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for kwargs in draws:
            assert gym.make(ID, **kwargs).unwrapped.uncertified == ()
    for name, (low, high, _, _) in PARAMETER_RANGES.items():
        if name == "ctrl_cost_weight":
            continue
        values = np.array([d[name] for d in draws])
        assert len(set(values.tolist())) > 20, name  # varied
        assert values.min() >= low and values.max() <= high, name
        if name not in ("dt", "desired_speed"):
            assert np.any(values == low) and np.any(values == high), name  # edges hit
    dts = np.array([d["dt"] for d in draws])
    assert np.any(dts == 0.01) and np.any(dts < 0.1) and np.any(dts == 0.5)
    assert {d["lead_profile"] for d in draws} == set(LEAD_PROFILES)


def test_certified_edges_are_edges() -> None:
    assert 4 <= len(EDGES) <= 10
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for kwargs in EDGES:
            env = gym.make(ID, **kwargs).unwrapped
            assert env.safety.certified
    # the default plant is certified over the whole dt range, the harsh lead is not
    assert EDGES[0] == {"dt": 0.5}
    assert any(e["dt"] < 0.1 for e in EDGES) and any(e.get("lead_max_brake") == 10.0 for e in EDGES)


def test_state_box_and_reset_box() -> None:
    """The box covers the start states, and its gap bound stays below the reset bound."""
    rng = np.random.default_rng(3)
    draws = EDGES + [AdaptiveCruiseEnv.sample_certified_kwargs(rng) for _ in range(30)]
    for kwargs in draws:
        env = gym.make(ID, **kwargs).unwrapped
        low, high = env.safety.state_box
        assert high[0] == env.speed_cap >= LEAD_SPEED_CAP and high[1] == LEAD_SPEED_CAP
        assert high[2] <= GAP_CAP
        for seed in range(5):
            env.reset(seed=seed)
            assert np.all(env.state >= low) and np.all(env.state <= high)
            assert env.safety.in_certified_set(env.state)
    # the largest gap bound over the corners of the whole accepted region, certified or not
    corner = {"force_coefficient": 0.05, "gravity": 1.0, "headway": 5.0, "dt": 0.5}
    for extra in ({}, {"mass": 500.0, "f0": 1000.0, "f1": 100.0, "f2": 5.0}):
        env = gym.make(ID, **corner, **extra).unwrapped
        assert env.safety.state_box[1][2] <= GAP_CAP


def test_the_certificate_uses_the_specs_rate_bounds() -> None:
    for kwargs in EDGES:
        env = gym.make(ID, **kwargs).unwrapped
        spec = env.safety
        plant = _plant({**_defaults(), **kwargs})
        xs = np.random.default_rng(0).uniform([0, 0, 0], [env.speed_cap, 40, 500], (500, 3))
        m0, mb = cruise_rate_bounds(plant, xs[:, 0], spec.dt)
        np.testing.assert_allclose(spec.barriers[0].rate_bound(xs, spec.dt), m0, rtol=1e-12)
        np.testing.assert_allclose(spec.barriers[1].rate_bound(xs, spec.dt), mb, rtol=1e-12)


def test_ego_speed_stays_in_the_box_when_the_terminal_speed_is_below_the_cap() -> None:
    env = gym.make(ID).unwrapped  # v_term = 129.7 m/s < 150
    env.reset(seed=0, options={"state": (env.speed_cap, 40.0, 1e6)})
    for _ in range(300):
        env.step(np.array([1.0], dtype=np.float32))
        assert env.state[0] <= env.speed_cap


def test_the_minimum_safe_gap_lies_in_the_certified_set() -> None:
    """On the boundary as the spec computes it, not a rounding error outside."""
    rng = np.random.default_rng(0)
    for _ in range(40):
        env = AdaptiveCruiseEnv(**AdaptiveCruiseEnv.sample_certified_kwargs(rng))
        for v in (0.0, 7.3, env.speed_cap):
            for vl in (0.0, 13.1, 40.0):
                x = np.array([v, vl, env.minimum_safe_gap(v, vl)])
                assert env.safety.in_certified_set(x), (v, vl, x)


@pytest.mark.parametrize("flag", ["terminate_on_violation"])
@pytest.mark.parametrize("value", ["False", 1, None, np.nan])
def test_flags_must_be_booleans(flag: str, value) -> None:
    with pytest.raises(ConfigurationError, match=f"{flag}=.*must be True or False"):
        AdaptiveCruiseEnv(**{flag: value})


@pytest.mark.parametrize("value", [[1650.0], np.array([1650.0]), "1650", True])
def test_numbers_must_be_single_numbers(value) -> None:
    with pytest.raises(ConfigurationError, match="mass=.*must be a single number"):
        AdaptiveCruiseEnv(mass=value)
