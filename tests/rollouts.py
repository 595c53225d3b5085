"""Filter inputs recorded along rollouts, shared by the filter tests."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import safe_envs  # noqa: F401  (registers the envs)
from wrappers import SafetyFilter

# choose(env, shield, x, obs, rng, episode) -> (record, action sent to the plant)
Choose = Callable[[gym.Env, SafetyFilter, np.ndarray, Any, np.random.Generator, int], tuple]


def rollout_records(
    env_id: str, count: int, seed: int, steps: int, choose: Choose, **kwargs: Any
) -> list:
    """``count`` records from episodes of ``steps`` steps (seeds ``seed``, ``seed + 1``, ...).

    Each step, ``choose`` sees the env, a filter on the episode's spec, the true
    state ``x`` and the observation, and returns what to record and the action
    to apply.
    """
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(seed)
    out: list = []
    episode = 0
    while len(out) < count:
        obs, _ = env.reset(seed=seed + episode)
        episode += 1
        shield = SafetyFilter(env.unwrapped.safety)
        for _ in range(steps):
            record, action = choose(env, shield, env.unwrapped.state, obs, rng, episode)
            out.append(record)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    return out[:count]
