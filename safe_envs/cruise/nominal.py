"""AdaptiveCruise's nominal controller: proportional speed tracking, blind to the lead car."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from safe_envs.spec import Array

__all__ = ["CruiseSpeedTracking"]


class _CruiseParameters(Protocol):
    """What the controller reads of an :class:`~safe_envs.cruise.env.AdaptiveCruiseEnv`.

    (A protocol, not an import of the env: the env imports this module, and the import
    graph counts imports for type checking too.)
    """

    desired_speed: float
    mass: float
    force_coefficient: float
    gravity: float

    def resistance(self, v: Any) -> Any:
        """``F_r(v)`` (N)."""


class CruiseSpeedTracking:
    """Proportional speed tracking with drag compensation, blind to the lead car.

    ``F = F_r(v) + m k (v_d - v)``, expressed as a fraction of ``c m g`` and
    clipped. The env's :meth:`~safe_envs.cruise.env.AdaptiveCruiseEnv.nominal_policy`.
    """

    def __init__(self, env: _CruiseParameters, gain: float = 1.0) -> None:
        self.env, self.gain = env, gain

    def __call__(self, obs: Array) -> Array:
        """Action for one observation (the env's layout: ``obs[0] = v / v_d``)."""
        env = self.env
        v = float(obs[0]) * env.desired_speed
        force = env.resistance(v) + env.mass * self.gain * (env.desired_speed - v)
        u = force / (env.force_coefficient * env.mass * env.gravity)
        return np.array([np.clip(u, -1.0, 1.0)], dtype=np.float32)
