"""The walker's nominal controller: a fixed-step gait, blind to the stones.

The env's ``nominal_policy()`` returns :class:`FixedStepGait`, which sees the env only as a
type (it reads the env's design and control period).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from safe_envs.errors import check_range
from safe_envs.spec import Array

if TYPE_CHECKING:
    from safe_envs.stepping_stones.env import SteppingStonesEnv

__all__ = ["FixedStepGait"]


class FixedStepGait:
    """A fixed-step-length gait, blind to the stones (:meth:`SteppingStonesEnv.nominal_policy`).

    Each step lands ``step_length`` ahead of the stance foot when the capture point is
    ``capture_offset`` beyond it (so the next step starts with ``xi' = capture_offset``: a
    steady gait on flat ground): the horizontal speed brings the foot there in the time
    ``T = ln((L + xi_off) / xi) / omega`` the capture point needs, and the foot follows the arc
    ``z_ref(sx) = apex (1 - (sx / L)^2)`` over the landing plane. Where the stones are not
    ``step_length`` apart it lands in a gap; behind the shield it is corrected.
    """

    def __init__(
        self,
        env: SteppingStonesEnv,
        step_length: float = 0.55,
        capture_offset: float = 0.2,
        apex: float = 0.1,
        height_gain: float = 15.0,
    ) -> None:
        self.env = env
        self.step_length = check_range("step_length", step_length, 0.0, 5.0, low_inclusive=False)
        self.capture_offset = check_range("capture_offset", capture_offset, 0.0, 5.0)
        self.apex = check_range("apex", apex, 0.0, 2.0)
        self.height_gain = check_range("height_gain", height_gain, 0.0, 1e3)

    def __call__(self, obs: Array) -> Array:
        """Action for one observation (the layout of :class:`SteppingStonesEnv`)."""
        env = self.env
        d = env.design
        xi, sx, sz = float(obs[2]), float(obs[3]), float(obs[4])
        length = self.step_length
        goal = length + self.capture_offset
        t_go = math.log(goal / xi) / d.omega if 0.0 < xi < goal else 0.0
        t_go = max(t_go, env.dt)
        ux = (length - sx) / t_go
        ratio = sx / length
        z_ref = self.apex * max(0.0, 1.0 - ratio * ratio)
        slope = -2.0 * self.apex * ratio / length if abs(ratio) < 1.0 else 0.0
        uz = self.height_gain * (z_ref - sz) + slope * ux
        if sx > length - 0.02 or t_go <= env.dt:  # at the step: put the foot down
            uz = min(uz, -sz / env.dt - 0.1)
        return np.array(
            [np.clip(ux / d.swing_speed, -1.0, 1.0), np.clip(uz / d.lift_speed, -1.0, 1.0)],
            dtype=np.float32,
        )
