"""AdaptiveCruise: an ego car follows a lead car (Ames et al., CDC 2014; chapter 9.3.5).

Its concepts, one module each, importing one way (each only from those above it):

- :mod:`safe_envs.cruise.params`: the constants, the accepted ranges, the frozen design
  data (``_Plant``, :class:`CruiseDesign`);
- :mod:`safe_envs.cruise.dynamics`: the ego's RK4 with its stop, the lead's exact motion,
  the spec's ``f`` and ``g``;
- :mod:`safe_envs.cruise.lead`: the lead profiles, one car and a batch;
- :mod:`safe_envs.cruise.barriers`: the headway and braking barriers, their rate bounds,
  the compiled fused terms, the spec;
- :mod:`safe_envs.cruise.region`: the certified region (conditions (H) and (B), the
  reasons, the samplers of certified kwargs and edges);
- :mod:`safe_envs.cruise.rewards`: the observation, reward, cost and info;
- :mod:`safe_envs.cruise.render`: the drawing;
- :mod:`safe_envs.cruise.env`: :class:`AdaptiveCruiseEnv`, its documentation page;
- :mod:`safe_envs.cruise.vector`: :class:`AdaptiveCruiseVectorEnv`;
- :mod:`safe_envs.cruise.nominal` and :mod:`safe_envs.cruise.reachability`: the nominal
  controller and the HJ problem, which see the env only as a type (the env imports them).
"""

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
