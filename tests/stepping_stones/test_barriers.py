"""SteppingStones: the barriers and constraints, the fused terms, the backup, the certificate."""

from __future__ import annotations

import numpy as np
import pytest

from safe_envs.stepping_stones import SteppingStonesEnv
from tests.stepping_stones.common import make_env
from wrappers import SafetyFilter
from wrappers.certify import certify


def _certified_states(env: SteppingStonesEnv, n: int, seed: int = 0) -> np.ndarray:
    """States of the certified set, drawn uniformly from the spec's state box."""
    spec = env.safety
    low, high = spec.state_box
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(o) for o in out) < n:
        xs = rng.uniform(low, high, size=(20_000, len(low)))
        values, _ = spec.barrier_values_and_grads(xs)
        cons = np.stack([c.h(xs) for c in spec.constraints], axis=-1)
        out.append(xs[np.all(values >= 0, axis=1) & np.all(cons >= 0, axis=1)])
    return np.concatenate(out)[:n]


def test_barrier_and_constraint_gradients_match_finite_differences() -> None:
    env = make_env()
    env.reset(seed=0)
    spec = env.safety
    xs = _certified_states(env, 40)
    eps = 1e-6
    for x in xs:
        for fn in (*spec.barriers, *spec.constraints):
            fd = np.array([(fn.h(x + e) - fn.h(x - e)) / (2 * eps) for e in np.eye(8) * eps])
            np.testing.assert_allclose(fn.grad(x), fd, rtol=1e-6, atol=1e-7, err_msg=fn.name)
    clf = spec.lyapunov
    assert clf is not None
    for x in xs[:10]:
        fd = np.array([(clf.V(x + e) - clf.V(x - e)) / (2 * eps) for e in np.eye(8) * eps])
        np.testing.assert_allclose(clf.grad(x), fd, rtol=1e-6, atol=1e-7)


def test_the_fused_terms_equal_the_generic_composition() -> None:
    env = make_env()
    env.reset(seed=0)
    spec = env.safety
    rng = np.random.default_rng(4)
    for x in np.concatenate([_certified_states(env, 50), rng.normal(size=(20, 8))]):
        fused, generic = spec.barrier_terms(x), spec.barrier_terms(x, generic=True)
        for a, b in zip(fused, generic, strict=True):
            np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-12,
                                       atol=1e-12)  # fmt: skip


def test_the_circles_admit_exactly_the_safe_interval_on_the_landing_plane() -> None:
    """Figure 9.5: inside C_1 and outside C_2 on the plane ahead of the stance foot is [a, b]."""
    env = make_env()
    env.reset(seed=0)
    spec = env.safety
    a, w = env.state[4], env.state[5]
    xs = np.linspace(0.001, a + w + 0.3, 5001)
    x = np.tile(env.state, (len(xs), 1))
    x[:, 2], x[:, 3] = xs, 0.0
    values, _ = spec.barrier_values_and_grads(x)
    admitted = xs[(values[:, 0] >= 0) & (values[:, 1] >= 0)]
    assert admitted.min() == pytest.approx(a, abs=2e-4) and admitted.max() == pytest.approx(
        a + w, abs=2e-4
    )


def test_the_backup_meets_every_row_of_the_filter_on_the_certified_set() -> None:
    env = make_env()
    env.reset(seed=0)
    spec = env.safety
    shield = SafetyFilter(spec)
    xs = _certified_states(env, 1000, seed=1)
    backups = spec.backup(xs)
    for x, u in zip(xs, backups, strict=True):
        _, rows, rhs = shield._rows(x)
        assert np.all(np.abs(u) <= 1.0)
        assert np.all(np.asarray(rows) @ u <= np.asarray(rhs) + 1e-9), x


def test_certify_passes_on_the_spec() -> None:
    env = make_env()
    env.reset(seed=0)
    report = certify(env.safety, 20_000, rate_samples=500, seed=3)
    assert report.passed, report.problems
    assert report.in_set > 300 and report.infeasible == 0
