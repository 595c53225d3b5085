"""What the two arm envs share: planar kinematics, route planning, the layout sampler, the drawing.

- :mod:`safe_envs.arms.kinematics`: forward kinematics, Jacobians and link clearances
  (chapter eq. 65);
- :mod:`safe_envs.arms.planning`: a joint-space wavefront planner around disks;
- :mod:`safe_envs.arms.layout`: the target and obstacles sampled at reset;
- :mod:`safe_envs.arms.render`: the picture ``render()`` draws.

A wing: :mod:`safe_envs.arm_reach` and :mod:`safe_envs.torque_arm` import it; it imports
only the core (never an env package).
"""
