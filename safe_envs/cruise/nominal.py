"""AdaptiveCruise's nominal controller: proportional speed tracking, blind to the lead car."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from safe_envs.spec import Array

if TYPE_CHECKING:
    from safe_envs.cruise.env import AdaptiveCruiseEnv

__all__ = ["CruiseSpeedTracking"]


class CruiseSpeedTracking:
    """Proportional speed tracking with drag compensation, blind to the lead car.

    ``F = F_r(v) + m k (v_d - v)``, expressed as a fraction of ``c m g`` and
    clipped. The env's :meth:`~AdaptiveCruiseEnv.nominal_policy`.
    """

    def __init__(self, env: AdaptiveCruiseEnv, gain: float = 1.0) -> None:
        self.env, self.gain = env, gain

    def __call__(self, obs: Array) -> Array:
        """Action for one observation (the layout of :class:`AdaptiveCruiseEnv`)."""
        env = self.env
        v = float(obs[0]) * env.desired_speed
        force = env.resistance(v) + env.mass * self.gain * (env.desired_speed - v)
        u = force / (env.force_coefficient * env.mass * env.gravity)
        return np.array([np.clip(u, -1.0, 1.0)], dtype=np.float32)
