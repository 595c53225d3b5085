"""AdaptiveCruise: an ego car follows a lead car (Ames et al., CDC 2014; chapter 9.3.5)."""

from safe_envs.cruise.env import AdaptiveCruiseEnv
from safe_envs.cruise.nominal import CruiseSpeedTracking
from safe_envs.cruise.params import (
    CERTIFICATE_CELLS,
    CERTIFIED_ALPHA,
    EGO_SPEED_CAP,
    GAP_CAP,
    LEAD_PROFILES,
    LEAD_SPEED_CAP,
    PARAMETER_RANGES,
    RK4_MAX_SUBSTEP,
    RK4_SUBSTEPS,
    CruiseDesign,
)
from safe_envs.cruise.reachability import cruise_parameters, cruise_problem
from safe_envs.cruise.vector import AdaptiveCruiseVectorEnv

__all__ = [
    "CERTIFICATE_CELLS",
    "CERTIFIED_ALPHA",
    "EGO_SPEED_CAP",
    "GAP_CAP",
    "LEAD_PROFILES",
    "LEAD_SPEED_CAP",
    "PARAMETER_RANGES",
    "RK4_MAX_SUBSTEP",
    "RK4_SUBSTEPS",
    "AdaptiveCruiseEnv",
    "AdaptiveCruiseVectorEnv",
    "CruiseDesign",
    "CruiseSpeedTracking",
    "cruise_parameters",
    "cruise_problem",
]
