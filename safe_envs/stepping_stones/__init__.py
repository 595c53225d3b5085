"""SteppingStones: a walker places each footstep on a stone (chapter 9.3.5, Figures 9.4 and 9.5).

The chapter's third application of the CLF-CBF QP (eq. 9.34), after Nguyen and
Sreenath ("Safety-critical control for dynamical bipedal walking with precise
footstep placement", 2015): a biped crosses discontinuous terrain, and per step
two circles through the ends of the next stone's safe interval, with the floor,
bound the region the swing foot may occupy, so that it can only touch down on
the stone (Figure 9.5). The walker is reduced to what footstep placement needs:
a linear inverted pendulum (LIP) over the stance foot and a kinematic swing foot
whose velocity is the action, with hybrid steps. See :class:`SteppingStonesEnv`
for the model and the certificate.

The package, one concept per module (each imports only from those above it; the gait sees
the env only as a type):

- :mod:`~safe_envs.stepping_stones.params`: the certificate's constants, the names of the
  barriers, constraints and state, the parameters' ranges;
- :mod:`~safe_envs.stepping_stones.design`: the LIP (:func:`lip_flow`) and
  :class:`WalkerDesign`, the safe set's constants derived by :func:`walker_design`;
- :mod:`~safe_envs.stepping_stones.barriers`: the barriers and constraints, their rate
  bounds, the filter's rows, the backup action, the footstep CLF and the spec;
- :mod:`~safe_envs.stepping_stones.terrain`: :class:`Terrain`, the walker on the stones, the
  touch-down guard (:func:`first_contact`) and the impact map;
- :mod:`~safe_envs.stepping_stones.region`: the certified region (its reasons, samples and
  edges);
- :mod:`~safe_envs.stepping_stones.nominal`: the fixed-step gait :class:`FixedStepGait`;
- :mod:`~safe_envs.stepping_stones.render`: the picture ``render()`` draws;
- :mod:`~safe_envs.stepping_stones.env`: :class:`SteppingStonesEnv`;
- :mod:`~safe_envs.stepping_stones.vector`: the native vector env
  :class:`SteppingStonesVectorEnv`.
"""

from safe_envs.stepping_stones.design import WalkerDesign, lip_flow, walker_design
from safe_envs.stepping_stones.env import SteppingStonesEnv
from safe_envs.stepping_stones.nominal import FixedStepGait
from safe_envs.stepping_stones.params import BARRIER_NAMES, CONSTRAINT_NAMES, PARAMETER_RANGES
from safe_envs.stepping_stones.terrain import Terrain, first_contact
from safe_envs.stepping_stones.vector import SteppingStonesVectorEnv

__all__ = [
    "BARRIER_NAMES",
    "CONSTRAINT_NAMES",
    "PARAMETER_RANGES",
    "FixedStepGait",
    "SteppingStonesEnv",
    "SteppingStonesVectorEnv",
    "Terrain",
    "WalkerDesign",
    "first_contact",
    "lip_flow",
    "walker_design",
]
