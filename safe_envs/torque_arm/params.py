"""TorqueArmReach's parameters: the option lists, the certified region's constants, the checks.

See :class:`~safe_envs.torque_arm.TorqueArmReachEnv`, "Safety" and "Certified Region", for
what each constant bounds. The checks raise a
:class:`~safe_envs.errors.ConfigurationError` naming the parameter, its value and the
allowed range.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safe_envs.errors import ConfigurationError, check_finite, check_range
from safe_envs.spec import Array

__all__ = [
    "BRAKING_FRACTION",
    "BRAKING_TIME",
    "CERTIFIED_COLLISION",
    "CERTIFIED_N_LINKS",
    "CLF_HORIZON",
    "COLLISION_MODES",
    "DEFAULT_ARM_LENGTH",
    "DEFAULT_ARM_MASS",
    "DEFAULT_BASE_TORQUE",
    "DEFAULT_TIP_RATE",
    "JERK_CAPS",
    "MASS_MODELS",
    "MAX_NOISE_RATIO",
    "MAX_SPEED_STEP",
    "MAX_SUBSTEP",
    "NOISE_BRAKING_SHARE",
    "NOISE_MODES",
    "RETREAT_ANGLE",
    "RETREAT_BARRIER_SHARE",
    "RETREAT_DAMPING",
    "RETREAT_RANGE",
    "RETREAT_SPEED",
    "RETREAT_SWEEPS",
    "SAMPLED_BOUND_SAFETY",
    "default_link_lengths",
    "default_link_masses",
    "default_max_joint_speed",
    "default_max_torque",
]

NOISE_MODES = ("uniform", "extreme", "adversarial")
COLLISION_MODES = ("links", "end_effector")
MASS_MODELS = ("rod", "point")

# The certified region (see TorqueArmReachEnv, "Certified Region").
#: link counts the certificate covers
CERTIFIED_N_LINKS = (2, 3, 4, 5, 6, 7, 8)
#: the collision modes of the certified region (the tip alone is not: class docstring)
CERTIFIED_COLLISION = ("links",)
#: largest certified torque_noise / max_torque (per joint)
MAX_NOISE_RATIO = 0.1
#: the braking deceleration is this fraction of the largest one the torque budget allows
BRAKING_FRACTION = 0.9
#: the noise may undo at most this share of the braking deceleration (the backup's margin)
NOISE_BRAKING_SHARE = 0.5
#: one period of the spec's largest torque may change a joint speed by at most this many
#: speed limits (the spec's action box shrinks until it does)
MAX_SPEED_STEP = 0.75
#: the sampled jerk table is raised by this factor
SAMPLED_BOUND_SAFETY = 1.25

# The defaults per link count: the same arm split into n equal links (n = 3: 1 m and
# 1 kg links, torque limits (30, 20, 10) N m, 0.5 rad/s).
#: the default arm's length (m), split into n equal links
DEFAULT_ARM_LENGTH = 3.0
#: the default arm's mass (kg), split into n equal links
DEFAULT_ARM_MASS = 3.0
#: the default torque limit of the base joint (N m); joint i (from 0) gets (n - i) / n of it
DEFAULT_BASE_TORQUE = 30.0
#: the default speed limits keep the last link's absolute rate n V at this (rad/s)
DEFAULT_TIP_RATE = 1.5
#: the backup's braking law decelerates like qd / BRAKING_TIME (s), at most b
BRAKING_TIME = 0.1
#: the backup's retreat: its speed (fraction of max_joint_speed) along the retreat direction
RETREAT_SPEED = 0.1
#: a cover point within this clearance (m) of an obstacle's cover circle steers the retreat
RETREAT_RANGE = 0.1
#: a joint within this angle (rad) of its limit steers the retreat
RETREAT_ANGLE = 0.2
#: the damping of the retreat's weighted least squares
RETREAT_DAMPING = 0.05
#: the retreat may spend at most this share of every high-order barrier's room ``k c``
RETREAT_BARRIER_SHARE = 0.5
#: sweeps of the retreat's projection onto the barriers' half-spaces (Hildreth's method)
RETREAT_SWEEPS = 60
#: speed caps (fractions of the speed limit) of the sampled jerk table
JERK_CAPS = (0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.25, 1.5)
#: integration: RK4 sub-steps of at most this many seconds
MAX_SUBSTEP = 0.005

#: the task CLF's look-ahead: ``V`` measures the pose the arm would coast to in this many s
CLF_HORIZON = 0.5


def default_link_lengths(n: int) -> tuple[float, ...]:
    """``DEFAULT_ARM_LENGTH / n`` per link (m): the reach is the same for every ``n``."""
    return (DEFAULT_ARM_LENGTH / n,) * n


def default_link_masses(n: int) -> tuple[float, ...]:
    """``DEFAULT_ARM_MASS / n`` per link (kg)."""
    return (DEFAULT_ARM_MASS / n,) * n


def default_max_torque(n: int) -> tuple[float, ...]:
    """``DEFAULT_BASE_TORQUE (n - i) / n`` for joint ``i = 0 .. n-1`` (N m).

    The proximal joints carry the arm: at 3 links ``(30, 20, 10)``.
    """
    return tuple(DEFAULT_BASE_TORQUE * (n - i) / n for i in range(n))


def default_max_joint_speed(n: int) -> float:
    """``DEFAULT_TIP_RATE / n`` (rad/s): the absolute rate of the last link stays bounded.

    With every joint at its limit the last link turns at ``n V``; the Coriolis and
    centrifugal torques grow with the square of it, and at a fixed ``V`` they exceed
    the default torque limits from 6 links on.
    """
    return DEFAULT_TIP_RATE / n


def _defaults_for(
    n: int, lengths: Any, masses: Any, torque: Any, speed: Any
) -> tuple[Any, Any, Any, Any]:
    """The given link lengths, masses, torque and speed limits, each ``None`` by its default."""
    return (
        default_link_lengths(n) if lengths is None else lengths,
        default_link_masses(n) if masses is None else masses,
        default_max_torque(n) if torque is None else torque,
        default_max_joint_speed(n) if speed is None else speed,
    )


# ---------------------------------------------------------------------- checks
def _check_count(name: str, value: Any, low: int, high: int, hint: str) -> int:
    """An integer parameter in ``[low, high]``; ``hint`` ends the message of a non-integer."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigurationError(f"{name}={value!r} must be an integer{hint}")
    return int(check_range(name, value, low, high))


def _per_link(
    name: str, value: Any, n: int, default: float | None, lo: float, hi: float
) -> tuple[float, ...]:
    """One number per link in ``[lo, hi]``: a single number for all, or ``n`` of them."""
    if value is None:
        assert default is not None
        return (default,) * n
    check_finite(name, value)
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ConfigurationError(f"{name} must be a number or have {n} entries, got {value!r}")
    for v in arr:
        check_range(name, float(v), lo, hi)
    return tuple(float(v) for v in arr)


def _check_angles(name: str, value: Any, n: int) -> Array:
    """``n`` joint angles (rad), each within ``+-1e3``."""
    check_finite(name, value)
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n,):
        raise ConfigurationError(f"{name} must have {n} entries, got {value!r}")
    if np.any(np.abs(arr) > 1e3):
        raise ConfigurationError(f"{name}={arr.tolist()} out of range [-1000, 1000] rad")
    return arr


def _check_target(target: Any, reach: float) -> Array:
    """A target ``(x, y)`` (m) within the arm's reach."""
    check_finite("target", target)
    arr = np.asarray(target, dtype=np.float64)
    if arr.shape != (2,):
        raise ConfigurationError(f"target must be (x, y), got {target!r}")
    if np.hypot(*arr) > reach:
        raise ConfigurationError(f"target={arr.tolist()} is out of reach (|target| <= {reach:g} m)")
    return arr


def _check_obstacles(obstacles: Any, reach: float) -> Array:
    """Obstacle rows ``(x, y, r)`` (m): positive radii, within ``1e3`` reaches."""
    check_finite("obstacles", obstacles)
    arr = np.asarray(obstacles, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise ConfigurationError(f"obstacles must be rows (x, y, r), got {obstacles!r}")
    if np.any(arr[:, 2] <= 0):
        raise ConfigurationError(f"obstacle radii must be positive, got {arr[:, 2].tolist()}")
    if np.any(np.abs(arr) > 1e3 * reach):
        raise ConfigurationError("obstacle coordinates and radii must lie within 1e3 reaches")
    return arr
