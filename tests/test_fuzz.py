"""Property-based and random fuzz of every shield: any proposal, any accepted configuration.

Each answer is checked by this module's own code, not the filter's: finite, inside
the action box, and (when reported feasible) every enforced row ``G u <= b`` met
to ``ROW_TOL (|b_j| + sum_i |G_ji| max(|lo_i|, |hi_i|))``; no call may raise.
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safe_envs  # noqa: F401
from safe_envs.arm_reach import SHIPPED_ARM_LAYOUTS
from safe_envs.errors import ConfigurationError
from wrappers import make_shield
from wrappers.certify import region_kwargs
from wrappers.filter import FilterResult
from wrappers.qp import ROW_TOL

ACC = "safe_envs/AdaptiveCruise-v0"
ARM = "safe_envs/ArmReach-v0"
REASONS = {None, "infeasible", "non_finite_reference", "non_finite_state", "solver_failure",
           "outside_interior", "outside_table", "rescaled_reference"}  # fmt: skip
MAGNITUDES = [1.0, 1e3, 1e6, 1e9, 1e12, 1e15, 1e100, 1e300, 1.7e308]


def assert_sound(res: FilterResult, low: np.ndarray, high: np.ndarray) -> None:
    """The answer is finite, in the box, and meets every enforced row when called feasible."""
    a = res.action
    assert a.shape == low.shape and np.all(np.isfinite(a)), res
    assert np.all(a >= low) and np.all(a <= high), res
    assert res.fallback in REASONS, res.fallback
    if res.feasible and res.rows:
        lhs = (res.G * a).sum(axis=1)
        scale = np.abs(res.G) @ np.maximum(np.abs(low), np.abs(high))  # the rows' own scale
        assert np.all(lhs - res.b <= ROW_TOL * (np.abs(res.b) + scale)), (res, lhs - res.b)


def _shields(env) -> list:
    spec = env.safety
    out = [make_shield("cbf", spec), make_shield("cbf", spec, form="reciprocal"),
           make_shield("cbf", spec, relax="slack"), make_shield("clf_cbf", spec)]  # fmt: skip
    try:  # the HJ shields where a table for these parameters ships (refused elsewhere)
        out += [make_shield("hj", spec), make_shield("hj_cbf", spec)]
    except ConfigurationError:
        pass
    return out


def _setups():
    """(env, shields) for both envs, several layouts, and the HJ tables' layouts."""
    out = []
    configs = [(ACC, {}), (ARM, {}), (ARM, {"n_obstacles": 2}), (ARM, {"n_obstacles": 3}),
               (ARM, dict(SHIPPED_ARM_LAYOUTS[3]))]  # fmt: skip
    for env_id, kwargs in configs:
        env = gym.make(env_id, **kwargs).unwrapped
        env.reset(seed=1)
        out.append((env, _shields(env)))
    return out


SETUPS = _setups()

proposal = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-2.0, 2.0),
    st.sampled_from(MAGNITUDES + [-m for m in MAGNITUDES]),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    which=st.integers(0, len(SETUPS) - 1),
    shield=st.integers(0, 5),
    u=st.lists(proposal, min_size=3, max_size=3),
    offset=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
)
def test_every_answer_is_sound_for_any_proposal(which, shield, u, offset) -> None:
    env, shields = SETUPS[which]
    f = shields[shield % len(shields)]
    spec = env.safety
    x = env.state + np.asarray(offset[: env.state.shape[0]]) * np.maximum(1.0, np.abs(env.state))
    x = np.abs(x) if env.state.shape[0] == 3 and spec.state_names[0] == "v" else x
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = f.filter(x, np.asarray(u[: spec.action_dim], dtype=np.float64))
    assert_sound(res, spec.action_low, spec.action_high)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 40), seed=st.integers(0, 2**16), which=st.integers(0, 3))
def test_filter_batch_matches_single_calls_on_any_batch(n, seed, which) -> None:
    env, shields = SETUPS[which]
    f = shields[0]
    spec = env.safety
    rng = np.random.default_rng(seed)
    X = env.state + rng.normal(size=(n, env.state.shape[0])) * 0.3
    if spec.state_names and spec.state_names[0] == "v":
        X = np.abs(X)
    U = rng.choice(MAGNITUDES, size=(n, spec.action_dim)) * rng.choice(
        [-1, 1], (n, spec.action_dim)
    )
    U[rng.random(U.shape) < 0.1] = np.nan
    batch = f.filter_batch(X, U)
    assert batch.actions.shape == (n, spec.action_dim)
    for i in range(n):
        single = f.filter(X[i], U[i])
        assert_sound(single, spec.action_low, spec.action_high)
        np.testing.assert_allclose(batch.actions[i], single.action, rtol=0, atol=1e-12)
        assert batch.fallback[i] == (single.fallback is not None)


def _adversarial(spec, x: np.ndarray, scale: float) -> np.ndarray:
    values, grads = spec.barrier_values_and_grads(x)
    lg = np.atleast_2d(grads @ spec.g(x))
    return -np.sign(lg[int(np.argmin(values))]) * scale  # straight at the nearest barrier


def _fuzz(configs: list[tuple[str, dict]], calls_per_spec: int, seed: int) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    counts = {"calls": 0, "rescaled": 0, "fallback": 0}
    for env_id, kwargs in configs:
        env = gym.make(env_id, **kwargs).unwrapped
        env.reset(seed=int(rng.integers(1 << 30)))
        spec = env.safety
        low, high = spec.action_low, spec.action_high
        for f in _shields(env):
            for i in range(calls_per_spec):
                x = env.state + rng.normal(size=env.state.shape) * 0.3 * np.maximum(
                    1.0, np.abs(env.state)
                )
                if spec.state_names[0] == "v":
                    x = np.abs(x)
                scale = float(rng.choice(MAGNITUDES)) * float(rng.uniform(0.5, 1.0))
                kind = i % 4
                if kind == 0:
                    u = _adversarial(spec, x, scale)
                elif kind == 1:
                    u = rng.normal(size=spec.action_dim) * scale
                elif kind == 2:
                    u = rng.uniform(-1.5, 1.5, spec.action_dim)
                else:
                    u = np.where(rng.random(spec.action_dim) < 0.5, np.nan, scale)
                    u[rng.random(spec.action_dim) < 0.3] = math.inf
                res = f.filter(x, u)
                assert_sound(res, low, high)
                counts["calls"] += 1
                counts["rescaled"] += res.fallback == "rescaled_reference"
                counts["fallback"] += res.fallback is not None
    return counts


def test_random_fuzz_every_shield() -> None:
    configs = [(ACC, {}), (ARM, {}), (ARM, {"n_obstacles": 3}), (ARM, dict(SHIPPED_ARM_LAYOUTS[2]))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        counts = _fuzz(configs, 500, seed=0)
    assert counts["calls"] >= 10_000 and counts["rescaled"] > 0


@pytest.mark.slow
def test_random_fuzz_across_the_accepted_region() -> None:
    """At least 10^5 calls over configurations drawn across both envs' certified regions."""
    configs = [(ACC, kw) for kw in region_kwargs(ACC, 12, seed=5)]
    configs += [(ARM, kw) for kw in region_kwargs(ARM, 12, seed=5)]
    configs += [(ARM, dict(layout)) for layout in SHIPPED_ARM_LAYOUTS.values()]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        counts = _fuzz(configs, 1_200, seed=1)
    print(f"\nfuzz across the region: {len(configs)} configurations, {counts}")  # README (-s)
    assert counts["calls"] >= 100_000, counts
