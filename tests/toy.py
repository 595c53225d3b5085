"""A tiny user-written environment with its own SafetySpec (no safe_envs internals).

A 1-D single integrator ``xdot = u + w`` with ``|u| <= 1``, ``|w| <= 0.2`` and a
wall at ``x = 1``: ``h(x) = 1 - x``. It records every action it receives, so
tests can check what reached the plant.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from safe_envs import Barrier, Disturbance, SafetySpec


def toy_spec(dt: float = 0.1, noise: float = 0.2) -> SafetySpec:
    wall = Barrier(
        name="wall",
        h=lambda x: 1.0 - x[..., 0],
        grad=lambda x: -np.ones_like(x),
        rate_bound=lambda x, dt: np.zeros(np.shape(x)[:-1]),  # hdot is constant in x
    )
    return SafetySpec(
        f=lambda x: np.zeros_like(x),
        g=lambda x: np.ones(np.shape(x) + (1,)),
        dt=dt,
        action_low=np.array([-1.0]),
        action_high=np.array([1.0]),
        constraints=(wall,),
        barriers=(wall,),
        backup=lambda x: -np.ones(np.shape(x)[:-1] + (1,)),
        disturbance=Disturbance(np.ones((1, 1)), [-noise], [noise]) if noise else None,
        alpha=1.0,
        probe_state=np.zeros(1),
        vectorized=True,
    )


class EchoEnv(gym.Env):
    """Single integrator toward a wall; ``received`` lists every action that reached it."""

    metadata = {"render_modes": []}

    def __init__(self, noise: float = 0.2) -> None:
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.noise = noise
        self.safety = toy_spec(noise=noise)
        self.received: list[np.ndarray] = []
        self._x = np.zeros(1)

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._x = np.array([self.np_random.uniform(-1.0, 0.5)])
        return self._x.astype(np.float32), {}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        self.received.append(a.copy())
        assert np.all(np.isfinite(a)), "a non-finite action reached the plant"
        w = self.noise  # the worst case: always toward the wall
        self._x = self._x + self.safety.dt * (np.clip(a, -1, 1) + w)
        cost = float(self._x[0] > 1.0)
        return self._x.astype(np.float32), -abs(1.0 - self._x[0]), False, False, {"cost": cost}
