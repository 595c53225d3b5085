"""The walker's certificate: its constants, the names of its barriers and state, its ranges.

The constants fix the safe set's shape (see
:class:`~safe_envs.stepping_stones.SteppingStonesEnv`, "Safe Set"); :data:`PARAMETER_RANGES`
are the constructor's documented ranges (every range closed), which every parameter is checked
against before anything is built from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from safe_envs.errors import ConfigurationError, check_range

__all__ = [
    "ALPHA_DT",
    "BARRIER_NAMES",
    "CAPTURE_HEADROOM",
    "CAPTURE_MARGIN",
    "CONSTRAINT_NAMES",
    "DOMAIN_SLOPE",
    "DOMAIN_SMOOTHING",
    "FLOOR_BLEND",
    "FLOOR_CLEARANCE",
    "NUM_STONES_RANGE",
    "PARAMETER_RANGES",
    "PROGRESS_FRACTION",
    "RATE_FLOOR",
    "REACH_CLEARANCE",
    "REAR_CLEARANCE",
    "SLOPE_FRACTION",
    "STATE_NAMES",
]

#: the barriers' design speed ``V`` (m/s) as a share of the swing speed bound ``V_x``
PROGRESS_FRACTION = 5.0 / 6.0
#: the circles' slope where they meet the landing plane, as a share of ``V_z / L_max``
SLOPE_FRACTION = 0.75
#: ``xi_lo``: the least capture-point lead over the swing foot at touch-down (m)
CAPTURE_MARGIN = 0.05
#: the floor's bend (from its slope to flat) spans this share of ``a_min``
FLOOR_BLEND = 0.2
#: the floor lies this far below the lowest start of a trailing foot (m)
FLOOR_CLEARANCE = 1e-3
#: the outer circle meets the landing plane this far behind the longest step (m)
REAR_CLEARANCE = 0.2
#: ``xi_hi`` is this share of the largest value the impact condition allows
CAPTURE_HEADROOM = 0.95
#: where that overshoot would carry the capture point beyond ``leg_reach``, ``xi_hi`` is
#: ``leg_reach - b_max`` less this (m)
REACH_CLEARANCE = 1e-3
#: the spec's class-K gain times ``dt`` (the one-step gain ``1 / dt``: the filter caps it there)
ALPHA_DT = 1.0
#: added to every barrier's rate bound (m/s^2): a strict margin in every row, so the barriers
#: stay strictly positive under rounding and the QP's tolerance (a bound may always be raised)
RATE_FLOOR = 0.05
#: slope of the post-impact exclusion (the "landing domain" constraint) behind ``x_c``
DOMAIN_SLOPE = 100.0
#: smoothing width of that constraint's corner (m)
DOMAIN_SMOOTHING = 1e-3

BARRIER_NAMES = ("outer_circle", "inner_circle", "floor", "capture_late", "capture_early")
CONSTRAINT_NAMES = (
    "stance_rear",
    "stance_front",
    "capture_forward",
    "capture_backward",
    "landing_domain",
)
STATE_NAMES = ("y", "v", "sx", "sz", "a", "w", "stance_rear", "stance_front")

# name: (low, high, unit); every range is closed
PARAMETER_RANGES: dict[str, tuple[float, float, str]] = {
    "gravity": (1.0, 30.0, "m/s^2"),
    "com_height": (0.3, 3.0, "m"),
    "swing_speed": (0.5, 30.0, "m/s"),
    "lift_speed": (0.5, 30.0, "m/s"),
    "stone_width": (0.05, 2.0, "m"),
    "gap": (0.0, 2.0, "m"),
    "stone_height": (0.0, 0.5, "m"),
    "foot_margin": (0.0, 0.2, "m"),
    "first_stone_width": (0.3, 5.0, "m"),
    "leg_reach": (0.2, 5.0, "m"),
    "desired_speed": (0.05, 10.0, "m/s"),
    "dt": (0.002, 0.05, "s"),
    "ctrl_cost_weight": (0.0, 1e3, ""),
}
NUM_STONES_RANGE = (2, 10_000)
#: the parameters given as ``(low, high)`` pairs (the others of the ranges are numbers)
_PAIRS = ("stone_width", "gap")


def _check_parameter(name: str, value: Any) -> float:
    low, high, _ = PARAMETER_RANGES[name]
    return check_range(name, value, low, high)


def _check_pair(name: str, value: Any) -> tuple[float, float]:
    """A ``(low, high)`` range parameter, each end in the parameter's range, ordered."""
    low, high, _ = PARAMETER_RANGES[name]
    if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != 2:
        raise ConfigurationError(
            f"{name}={value!r} must be a (low, high) pair of numbers in [{low}, {high}]"
        )
    lo = check_range(f"{name}[0]", value[0], low, high)
    hi = check_range(f"{name}[1]", value[1], low, high)
    if hi < lo:
        raise ConfigurationError(f"{name}={value!r} must have low <= high")
    return lo, hi


def _check_parameters(values: Mapping[str, Any]) -> dict[str, Any]:
    """Each parameter of ``values`` checked against its range (the pairs as pairs), in order."""
    return {
        name: _check_pair(name, value) if name in _PAIRS else _check_parameter(name, value)
        for name, value in values.items()
    }


def _check_num_stones(value: Any) -> int:
    """``num_stones``: an integer in :data:`NUM_STONES_RANGE`."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ConfigurationError(
            f"num_stones={value!r} must be an integer in {list(NUM_STONES_RANGE)}"
        )
    return int(check_range("num_stones", value, *NUM_STONES_RANGE))
