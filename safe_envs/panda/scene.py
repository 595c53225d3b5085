"""PandaReach's MuJoCo scene: the Franka Panda of ``gymnasium-robotics``' assets, torque-driven.

The arm's kinematics, masses and collision meshes are those of the Franka model shipped in
the ``gymnasium-robotics`` wheel (``envs/assets/kitchen_franka/franka_assets``: the chain
of Franka's published parameters, joint ranges from Franka's control constants); read
from the installed wheel, nothing downloaded. What this scene changes, and why:

* **torque control**: seven ``motor`` actuators with Franka's torque limits as gears (87 N m
  on joints 1-4, 12 N m on 5-7; the actions are in ``[-1, 1]``) instead of the kitchen's
  position servos. A motor is exactly control-affine over its whole range; a force-clamped
  servo is not (its force saturates at ``forcerange`` as a function of the state), so a
  certificate over the servo would cover only the states where it does not clamp;
* **gravity compensated** (``gravcomp="1"`` on every link): the commanded torque is on top
  of the arm's weight, as on Franka's own torque interface, where the robot's controller
  compensates gravity;
* **joint damping** 1 N m s/rad on joints 1-4 and 0.5 on 5-7, armature 0.1 kg m^2 (the
  kitchen's 100 and 10 stand in for servo friction and would leave the motors no torque
  to move with);
* **no fingers** (the hand is rigid): a reaching task;
* **no contacts**: the collision meshes (group 3) have ``contype = conaffinity = 0``, so
  MuJoCo simulates no self-contact (the spec's model has none: a contact force would be
  a disturbance it does not declare); they are what ``mj_geomDistance`` measures to the
  keep-outs. Self-collision is not a constraint of this scene;
* **keep-out geoms** ``obstacle_0``, ``obstacle_1`` (spheres), ``shelf`` (a box) and
  ``table`` (the plane the arm stands on) on the world body with ``contype = conaffinity =
  0``: they exert no force (the dynamics are the arm's alone) and MuJoCo's
  ``mj_geomDistance`` judges the clearance to them; each episode moves and sizes them;
* MuJoCo's semi-implicit Euler at ``timestep = 2 ms``, the model's own.
"""

from __future__ import annotations

import importlib.util
import os
import re

__all__ = ["HOME", "KEEP_OUT", "TORQUE_LIMITS", "franka_assets", "scene_xml"]

#: the arm's home pose (rad): elbow up, the hand pointing down
HOME = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
#: the keep-out geoms' names
KEEP_OUT = ("obstacle_0", "obstacle_1", "shelf", "table")
#: Franka's joint torque limits, N m: the motors' gears (the actions are in [-1, 1])
TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)


def franka_assets() -> str:
    """The installed ``gymnasium-robotics``' Franka asset folder (its package is not imported)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise ModuleNotFoundError(
            "the Panda scene needs the Franka model of gymnasium-robotics: "
            "pip install 'safe-envs[mujoco]'"
        )
    path = os.path.join(os.path.dirname(spec.origin), "envs", "assets", "kitchen_franka",
                        "franka_assets")  # fmt: skip
    if not os.path.isdir(path):
        raise FileNotFoundError(
            f"no Franka assets at {path} (gymnasium-robotics >= 1.4 ships them)"
        )
    return path


def _chain(assets: str) -> str:
    """The Franka chain without the fingers, joints in this scene's classes."""
    with open(os.path.join(assets, "chain.xml"), encoding="utf-8") as fh:
        text = fh.read()
    body = text[text.index("<body") : text.rindex("</mujocoinclude>")]
    body = re.sub(r"<body name=\"panda0_leftfinger\".*?</body>", "", body, flags=re.S)
    body = re.sub(r"<body name=\"panda0_rightfinger\".*?</body>", "", body, flags=re.S)
    body = body.replace("<body ", '<body gravcomp="1" ')  # Franka's torque interface
    return body.replace("robot:panda0_", "")


def scene_xml() -> str:
    """The scene's MJCF (meshes from the installed assets)."""
    assets = franka_assets()
    meshes = "".join(
        f'<mesh name="{part}_{kind}" file="{folder}/{part}.stl"/>'
        for part in ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand")
        for kind, folder in (("col", "collision"), ("viz", "visual"))
    )
    motors = "".join(
        f'<motor name="joint{i}" joint="joint{i}" gear="{lim}" ctrlrange="-1 1"/>'
        for i, lim in zip(range(1, 8), TORQUE_LIMITS, strict=True)
    )
    return f"""
<mujoco model="panda_reach">
  <compiler angle="radian" meshdir="{os.path.join(assets, "meshes")}"/>
  <option timestep="0.002" integrator="Euler"/>
  <asset>{meshes}</asset>
  <default>
    <default class="panda">
      <joint pos="0 0 0" axis="0 0 1" limited="true" armature="0.1"/>
      <default class="panda_viz"><geom contype="0" conaffinity="0" group="0" type="mesh"
        rgba=".95 .99 .92 1" mass="0"/></default>
      <default class="panda_col"><geom contype="0" conaffinity="0" group="3" type="mesh"
        rgba=".5 .6 .7 1"/></default>
      <default class="panda_arm"><joint damping="1"/></default>
      <default class="panda_forearm"><joint damping="0.5"/></default>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="table" type="plane" size="1.5 1.5 0.1" rgba=".8 .8 .8 1" contype="0"
      conaffinity="0"/>
    {_chain(assets)}
    <geom name="obstacle_0" type="sphere" size="0.08" pos="0.5 0.3 0.5" contype="0"
      conaffinity="0" group="1" rgba=".9 .2 .2 .5"/>
    <geom name="obstacle_1" type="sphere" size="0.08" pos="0.5 -0.3 0.5" contype="0"
      conaffinity="0" group="1" rgba=".9 .2 .2 .5"/>
    <geom name="shelf" type="box" size="0.15 0.3 0.015" pos="0.6 0 0.3" contype="0"
      conaffinity="0" group="1" rgba=".6 .4 .2 .6"/>
    <site name="target" pos="0.5 0 0.5" size="0.02" rgba=".1 .8 .1 1"/>
  </worldbody>
  <actuator>{motors}</actuator>
</mujoco>
"""
