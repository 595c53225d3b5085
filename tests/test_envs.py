"""Tests every registered environment must pass (parametrized over the ids)."""

from __future__ import annotations

import ast
import inspect
import pickle
import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import safe_envs

IDS = sorted(safe_envs.ENV_IDS)


def _rollout(env: gym.Env, actions: list[np.ndarray], seed: int):
    out = [env.reset(seed=seed)]
    for a in actions:
        out.append(env.step(a))
    return out


def _assert_same(a, b) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _assert_same(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


def test_gymnasium_check_env(env_id: str) -> None:
    env = gym.make(env_id)
    gym_check_env(env.unwrapped, skip_render_check=True)


def test_sb3_check_env(env_id: str) -> None:
    from stable_baselines3.common.env_checker import check_env

    check_env(gym.make(env_id), warn=True)


def test_seeded_determinism_is_exact(env_id: str) -> None:
    space = gym.make(env_id).action_space
    space.seed(123)
    actions = [space.sample() for _ in range(60)]
    first = _rollout(gym.make(env_id), actions, seed=7)
    second = _rollout(gym.make(env_id), actions, seed=7)
    _assert_same(first, second)
    third = _rollout(gym.make(env_id), actions, seed=8)
    assert not np.array_equal(first[0][0], third[0][0])


def test_pickle_round_trip_continues_identically(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(10):
        env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.unwrapped.state, env.unwrapped.state)
    for _ in range(20):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        _assert_same(env.step(a), clone.step(a))


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec(env_id: str, mode: str) -> None:
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode)
    try:
        obs, infos = envs.reset(seed=0)
        assert obs.shape == (2,) + envs.single_observation_space.shape
        for _ in range(5):
            obs, rew, term, trunc, infos = envs.step(envs.action_space.sample())
        assert rew.shape == (2,) and "cost" in infos
    finally:
        envs.close()


def test_cost_is_the_constraint_indicator_of_the_true_state(env_id: str) -> None:
    env = gym.make(env_id)
    rng = np.random.default_rng(1)
    violations = 0
    for episode in range(5):
        env.reset(seed=episode)
        spec = env.unwrapped.safety
        # drive hard one way (a constant extreme action), then randomly
        push = rng.choice([-1.0, 1.0], size=env.action_space.shape)
        for t in range(150):
            a = push if t < 75 else rng.uniform(-1, 1, env.action_space.shape)
            _, _, terminated, truncated, info = env.step(a.astype(np.float32))
            x = env.unwrapped.state
            expected = float(any(c.h(x) < 0 for c in spec.constraints))
            assert info["cost"] == expected
            np.testing.assert_allclose(info["constraint_values"], spec.constraint_values(x))
            violations += expected
            if terminated or truncated:
                break
    assert violations > 0, "the test must see violations to mean anything"


def test_state_is_a_copy(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    s = env.unwrapped.state
    s[:] = 1e6
    assert not np.allclose(env.unwrapped.state, 1e6)


def test_barrier_gradients_match_finite_differences(env_id: str) -> None:
    env = gym.make(env_id)
    rng = np.random.default_rng(2)
    for seed in range(5):
        env.reset(seed=seed)
        spec = env.unwrapped.safety
        x0 = env.unwrapped.state
        for _ in range(20):
            x = x0 + rng.normal(scale=0.3, size=x0.shape) * np.maximum(1.0, np.abs(x0))
            eps = 1e-6 * np.maximum(1.0, np.abs(x))
            steps = list(enumerate(np.diag(eps)))
            for barrier in spec.constraints:
                fd = np.array(
                    [(barrier.h(x + e) - barrier.h(x - e)) / (2 * e[i]) for i, e in steps]
                )
                np.testing.assert_allclose(barrier.grad(x), fd, rtol=1e-5, atol=1e-6)
            # the barriers' differences from one call per point that returns every barrier's
            # value (each barrier's own h is checked equal to its entry at x just below)
            stacked = [
                (spec.barrier_values_and_grads(x + e)[0] - spec.barrier_values_and_grads(x - e)[0])
                / (2 * e[i])
                for i, e in steps
            ]
            fd_barriers = np.stack(stacked, axis=-1)  # (k, n)
            for j, barrier in enumerate(spec.barriers):
                np.testing.assert_allclose(barrier.grad(x), fd_barriers[j], rtol=1e-5, atol=1e-6)
            values, grads = spec.barrier_values_and_grads(x)
            np.testing.assert_allclose(values, [b.h(x) for b in spec.barriers])
            np.testing.assert_allclose(grads, [b.grad(x) for b in spec.barriers])


def test_spec_callables_broadcast_over_batches(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    spec = env.unwrapped.safety
    assert spec.vectorized
    rng = np.random.default_rng(3)
    x0 = env.unwrapped.state
    xs = x0 + rng.normal(size=(7,) + x0.shape)
    values, grads = spec.barrier_values_and_grads(xs)
    for i, x in enumerate(xs):
        np.testing.assert_allclose(spec.f(xs)[i], spec.f(x))
        np.testing.assert_allclose(spec.g(xs)[i], spec.g(x))
        np.testing.assert_allclose(spec.backup(xs)[i], spec.backup(x))
        v1, g1 = spec.barrier_values_and_grads(x)
        np.testing.assert_allclose(values[i], v1)
        np.testing.assert_allclose(grads[i], g1)
        for b in spec.barriers:
            np.testing.assert_allclose(b.rate_bound(xs, spec.dt)[i], b.rate_bound(x, spec.dt))


def test_out_of_bounds_action_is_clipped_and_flagged(env_id: str) -> None:
    a_env, b_env = gym.make(env_id), gym.make(env_id)
    a_env.reset(seed=5)
    b_env.reset(seed=5)
    big = np.full(a_env.action_space.shape, 7.0, dtype=np.float32)
    _, _, _, _, info = a_env.step(big)
    _, _, _, _, info_ref = b_env.step(np.ones(b_env.action_space.shape, dtype=np.float32))
    assert info["action_clipped"] and not info_ref["action_clipped"]
    np.testing.assert_array_equal(a_env.unwrapped.state, b_env.unwrapped.state)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises_and_leaves_state_unchanged(env_id: str, bad: float) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    before = env.unwrapped.state
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[0] = bad
    with pytest.raises(ValueError, match="finite"):
        env.step(action)
    np.testing.assert_array_equal(env.unwrapped.state, before)


def test_wrong_action_shape_raises(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(7))


def _documented_arguments(cls: type) -> dict[str, str]:
    doc = inspect.getdoc(cls) or ""
    section = doc.split("## Arguments", 1)[1].split("## Version History", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 3 and cells[0].startswith("``"):
            rows[cells[0].strip("`")] = cells[2].strip("`")
    return rows


def test_documented_defaults_equal_the_code(env_id: str) -> None:
    cls = gym.spec(env_id).entry_point
    module, name = cls.split(":")
    env_cls = getattr(__import__(module, fromlist=[name]), name)
    documented = _documented_arguments(env_cls)
    params = inspect.signature(env_cls.__init__).parameters
    for pname, param in params.items():
        if pname == "self":
            continue
        assert pname in documented, f"{pname} missing from the Arguments table"
        assert ast.literal_eval(documented[pname]) == param.default, pname
    steps = gym.spec(env_id).max_episode_steps
    assert re.search(rf"max_episode_steps={steps}\b", inspect.getdoc(env_cls) or "")


@pytest.mark.parametrize("mode", ["rgb_array", "human"])
def test_render_headless(env_id: str, mode: str) -> None:
    env = gym.make(env_id, render_mode=mode)
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.action_space.sample())
        frame = env.render()
        if mode == "rgb_array":
            assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
            assert frame.std() > 0
        else:
            assert frame is None
    env.close()


def test_bad_render_mode_is_rejected(env_id: str) -> None:
    with pytest.raises(ValueError, match="render_mode"):
        gym.make(env_id, render_mode="rgb")
