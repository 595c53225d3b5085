"""AdaptiveCruise's parameters: the constants, the accepted ranges and the frozen design data.

:class:`_Plant` holds the parameters the certificate depends on, :class:`CruiseDesign`
the whole configuration of an env with the constants its step and its spec derive from
it. Both are built once, by the constructor; the other modules of the package are free
functions of them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

from safe_envs.errors import check_range

__all__ = [
    "CERTIFICATE_CELLS",
    "CERTIFIED_ALPHA",
    "EGO_SPEED_CAP",
    "ENV_ID",
    "GAP_CAP",
    "LEAD_PROFILES",
    "LEAD_SPEED_CAP",
    "PARAMETER_RANGES",
    "RK4_MAX_SUBSTEP",
    "RK4_SUBSTEPS",
    "CruiseDesign",
    "cruise_design",
    "rk4_substeps",
]

ENV_ID = "safe_envs/AdaptiveCruise-v0"  # the id the env registers under
LEAD_PROFILES = ("constant", "sinusoidal", "stop_and_go", "hard_braking", "random")
LEAD_SPEED_CAP = 40.0  # m/s; the lead never accelerates past it
EGO_SPEED_CAP = 150.0  # m/s; the certificate covers ego speeds up to min(v_term, this), >= 40
GAP_CAP = 1.0e6  # m; the largest gap a reset state may have
RK4_SUBSTEPS = 10  # the fewest RK4 sub-steps per control period
RK4_MAX_SUBSTEP = 0.01  # s; longer periods get more sub-steps
CERTIFIED_ALPHA = 1.0  # the spec's linear class-K gain
CERTIFICATE_CELLS = 2048  # speed cells of the construction-time check
_COMPILED_MIN = 64  # batches of more states than this go through the compiled spec callables

# name: (low, high, low_inclusive, unit); every range is closed unless low_inclusive is False
PARAMETER_RANGES: dict[str, tuple[float, float, bool, str]] = {
    "mass": (500.0, 50_000.0, True, "kg"),
    "f0": (0.0, 1000.0, True, "N"),
    "f1": (0.0, 100.0, True, "N s/m"),
    "f2": (0.0, 5.0, True, "N s^2/m^2"),
    "gravity": (1.0, 30.0, True, "m/s^2"),
    "force_coefficient": (0.05, 1.0, True, ""),
    "desired_speed": (0.0, LEAD_SPEED_CAP, False, "m/s"),
    "headway": (0.5, 5.0, True, "s"),
    "lead_speed": (0.0, LEAD_SPEED_CAP, True, "m/s"),
    "lead_max_brake": (0.5, 10.0, True, "m/s^2"),
    "lead_max_accel": (0.0, 5.0, True, "m/s^2"),
    "dt": (0.01, 0.5, True, "s"),
    "ctrl_cost_weight": (0.0, math.inf, True, ""),
}


def _check_parameter(name: str, value: Any) -> float:
    """``check_range`` against :data:`PARAMETER_RANGES` (the error names the value and range)."""
    low, high, low_inclusive, _ = PARAMETER_RANGES[name]
    return check_range(name, value, low, high, low_inclusive=low_inclusive)


def rk4_substeps(duration: float) -> int:
    """The RK4 sub-steps over ``duration`` (s): ``max(10, ceil(duration / 0.01 s))``."""
    return max(RK4_SUBSTEPS, math.ceil(round(duration / RK4_MAX_SUBSTEP, 9)))


class _Plant(NamedTuple):
    """The parameters the certificate depends on (``a = c g``)."""

    mass: float
    f0: float
    f1: float
    f2: float
    a: float
    headway: float
    lead_max_brake: float
    lead_max_accel: float

    @property
    def b(self) -> float:
        """The lead's braking bound of the braking barrier, ``max(lead_max_brake, a)``."""
        return max(self.lead_max_brake, self.a)

    def resistance(self, v: Any) -> Any:
        """``F_r(v) = f0 + f1 v + f2 v^2`` (N); ``v`` a float or an array."""
        return self.f0 + self.f1 * v + self.f2 * v * v

    def terminal_speed(self) -> float:
        """``v_term``, where ``F_r(v) = c m g`` (``0``: the car cannot move; ``inf``: no drag)."""
        spare = self.a * self.mass - self.f0
        if spare <= 0.0:
            return 0.0
        denom = self.f1 + math.sqrt(self.f1 * self.f1 + 4.0 * self.f2 * spare)
        return math.inf if denom == 0.0 else 2.0 * spare / denom

    def speed_cap(self) -> float:
        """``V = max(40, min(v_term, 150))`` m/s: the ego speeds the certificate covers."""
        return max(LEAD_SPEED_CAP, min(self.terminal_speed(), EGO_SPEED_CAP))


def _plant(params: Mapping[str, Any]) -> _Plant:
    """The certificate's parameters from the constructor's (``a = c g``)."""
    return _Plant(
        mass=float(params["mass"]),
        f0=float(params["f0"]),
        f1=float(params["f1"]),
        f2=float(params["f2"]),
        a=float(params["force_coefficient"]) * float(params["gravity"]),
        headway=float(params["headway"]),
        lead_max_brake=float(params["lead_max_brake"]),
        lead_max_accel=float(params["lead_max_accel"]),
    )


class CruiseDesign(NamedTuple):
    """One AdaptiveCruise configuration and the constants its step and its spec use.

    Built by :func:`cruise_design` from the checked constructor arguments; the same for
    every episode (the lead profile's draws are the episode's, not the design's).
    """

    plant: _Plant  # what the certificate depends on: m, f0, f1, f2, a = c g, T_h, the lead
    dt: float  # the control period, s
    desired_speed: float  # v_d, m/s
    lead_speed: float  # the lead's initial (and cruise) speed, m/s
    lead_profile: str  # one of LEAD_PROFILES
    ctrl_cost_weight: float  # w_ctrl
    terminate_on_violation: bool
    force_scale: float  # c m g: N per action unit
    substeps: int  # RK4 sub-steps per control period
    h: float  # the RK4 sub-step, dt / substeps, s
    dt2: float  # dt^2, s^2
    c1: float  # vdot's v term, -f1 / m
    c2: float  # vdot's v^2 term, -f2 / m


def cruise_design(
    params: Mapping[str, float], lead_profile: str, terminate_on_violation: bool
) -> CruiseDesign:
    """The design of the checked constructor arguments (``params``: the numbers, by name)."""
    mass, dt = params["mass"], params["dt"]
    substeps = rk4_substeps(dt)
    return CruiseDesign(
        plant=_plant(params),
        dt=dt,
        desired_speed=params["desired_speed"],
        lead_speed=params["lead_speed"],
        lead_profile=lead_profile,
        ctrl_cost_weight=params["ctrl_cost_weight"],
        terminate_on_violation=terminate_on_violation,
        force_scale=params["force_coefficient"] * mass * params["gravity"],
        substeps=substeps,
        h=dt / substeps,
        dt2=dt**2,
        c1=-params["f1"] / mass,
        c2=-params["f2"] / mass,
    )
