"""Helpers shared by the arm envs' tests: finite differences and shield-breaking proposals."""

from __future__ import annotations

from typing import Any

import numpy as np


def proposal(kind: str, env: Any, rng: np.random.Generator) -> np.ndarray:
    """A proposal of ``kind`` for the unwrapped arm ``env`` at its true state.

    ``random`` (uniform in the box), ``full`` (a random box vertex), ``huge`` (+-1e300),
    ``nan``, or ``adversarial``: the box vertex that drives the smallest barrier down fastest.
    """
    n = env.n_links
    if kind == "random":
        return rng.uniform(-1, 1, n)
    if kind == "full":
        return rng.choice([-1.0, 1.0], n)
    if kind == "huge":
        return rng.choice([-1e300, 1e300], n)
    if kind == "nan":
        return np.full(n, np.nan)
    values, grads = env.safety.barrier_values_and_grads(env.state)
    j = int(np.argmin(values))
    return -np.sign(grads[j] @ env.safety.g(env.state))


def finite_differences(fun: Any, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central differences of ``fun`` at ``x``, the last axis over ``x``'s coordinates."""
    cols = []
    for k in range(x.shape[0]):
        e = np.zeros_like(x)
        e[k] = eps
        cols.append((np.asarray(fun(x + e)) - np.asarray(fun(x - e))) / (2 * eps))
    return np.stack(cols, axis=-1)
