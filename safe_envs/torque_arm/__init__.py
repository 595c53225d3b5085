"""TorqueArmReach: a torque-controlled planar arm (chapter eq. 9.2) whose links avoid obstacles.

The chapter's manipulator model ``M(q) qdd + C(q, qd) qd + N(q) = B u`` (eq.
9.2, with ``N`` gravity plus viscous friction and ``B u`` the joint torques)
as a Gymnasium environment. The position constraints have relative degree two
under torque (``L_g c = 0``), so the certified barriers are high-order CBFs
(``psi = cdot + k c``) on a cover of each link, with a gain certified for the
torque limits: see :class:`TorqueArmReachEnv`, "Safety".

The package, one concept per module (imports run one way, top to bottom):

- :mod:`~safe_envs.torque_arm.params`: the option lists and the certified region's constants;
- :mod:`~safe_envs.torque_arm.dynamics`: :class:`ArmDynamics` (eq. 9.2), its compiled kernels
  and the sampled bounds of the certificate;
- :mod:`~safe_envs.torque_arm.barriers`: the barrier rows in one compiled pass;
- :mod:`~safe_envs.torque_arm.nominal`: the reaching controllers (they see the env as a type);
- :mod:`~safe_envs.torque_arm.env`: :class:`TorqueArmReachEnv`;
- :mod:`~safe_envs.torque_arm.vector`: :class:`TorqueArmReachVectorEnv`.
"""

from safe_envs.torque_arm.dynamics import ArmDynamics
from safe_envs.torque_arm.env import TorqueArmReachEnv
from safe_envs.torque_arm.nominal import ClfReaching, ComputedTorqueReaching
from safe_envs.torque_arm.vector import TorqueArmReachVectorEnv

__all__ = [
    "ArmDynamics",
    "ClfReaching",
    "ComputedTorqueReaching",
    "TorqueArmReachEnv",
    "TorqueArmReachVectorEnv",
]
