"""TorqueArmReach: a torque-controlled planar arm (chapter eq. 9.2) whose links avoid obstacles.

The chapter's manipulator model ``M(q) qdd + C(q, qd) qd + N(q) = B u`` (eq.
9.2, with ``N`` gravity plus viscous friction and ``B u`` the joint torques)
as a Gymnasium environment. The position constraints have relative degree two
under torque (``L_g c = 0``), so the certified barriers are high-order CBFs
(``psi = cdot + k c``) on a cover of each link, with a gain certified for the
torque limits: see :class:`TorqueArmReachEnv`, "Safety".

One concept per module; each imports only those above it (and the core and
:mod:`safe_envs.arms`):

- :mod:`~safe_envs.torque_arm.params`: the option lists, the certified region's constants
  and the parameter checks;
- :mod:`~safe_envs.torque_arm.dynamics`: :class:`ArmDynamics` (eq. 9.2), its compiled
  kernels, the control-affine model and the sampled bounds of the certificate;
- :mod:`~safe_envs.torque_arm.design`: :class:`TorqueArmDesign`, the configuration's
  derived constants (frozen);
- :mod:`~safe_envs.torque_arm.barriers`: the spec's rows, one by one and in one compiled
  pass;
- :mod:`~safe_envs.torque_arm.backup`: the braking backup and its retreat;
- :mod:`~safe_envs.torque_arm.region`: the certified region, its sampler and edges;
- :mod:`~safe_envs.torque_arm.layout`: which sampled layouts an episode accepts;
- :mod:`~safe_envs.torque_arm.observe`: the observation, the infos' margins, the figures;
- :mod:`~safe_envs.torque_arm.nominal`: the reaching controllers (they see the env as a
  type);
- :mod:`~safe_envs.torque_arm.env`: :class:`TorqueArmReachEnv`;
- :mod:`~safe_envs.torque_arm.vector`: :class:`TorqueArmReachVectorEnv`.
"""

from safe_envs.torque_arm.design import TorqueArmDesign
from safe_envs.torque_arm.dynamics import ArmDynamics
from safe_envs.torque_arm.env import TorqueArmReachEnv
from safe_envs.torque_arm.nominal import ClfReaching, ComputedTorqueReaching
from safe_envs.torque_arm.vector import TorqueArmReachVectorEnv

__all__ = [
    "ArmDynamics",
    "ClfReaching",
    "ComputedTorqueReaching",
    "TorqueArmDesign",
    "TorqueArmReachEnv",
    "TorqueArmReachVectorEnv",
]
