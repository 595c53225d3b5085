"""The Franka Panda scene loads from the installed assets; its certificate's verdict."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("gymnasium_robotics")  # (only its asset files are read)

from safe_envs.errors import refusal_kind  # noqa: E402
from safe_envs.mujoco_robot.design import mujoco_arm_design  # noqa: E402
from safe_envs.mujoco_robot.model import controlled_joints  # noqa: E402
from safe_envs.mujoco_robot.plant import robot_collision_geoms  # noqa: E402
from safe_envs.panda.scene import HOME, KEEP_OUT, scene_xml  # noqa: E402


def test_the_scene_is_the_torque_driven_arm():
    """Seven hinges, seven motors at Franka's torque limits, the keep-outs force-free."""
    model = mujoco.MjModel.from_xml_string(scene_xml())
    assert model.nq == model.nu == 7
    assert np.allclose(model.actuator_gear[:, 0], [87, 87, 87, 87, 12, 12, 12])
    assert np.allclose(model.actuator_ctrlrange, [[-1, 1]] * 7)
    for name in KEEP_OUT:
        g = model.geom(name).id
        assert model.geom_contype[g] == model.geom_conaffinity[g] == 0
    data = mujoco.MjData(model)
    data.qpos[:] = HOME
    mujoco.mj_step(model, data)  # gravity compensated: at rest the arm stays
    assert np.max(np.abs(data.qvel)) < 1e-9


def test_the_panda_is_refused_by_the_method():
    """At 2 ms x 10 and 1 rad/s the sampled bounds leave no action box: method:, named."""
    model = mujoco.MjModel.from_xml_string(scene_xml())
    joints = controlled_joints(model)
    geoms = [g for g in range(model.ngeom) if model.geom_group[g] == 3]
    assert robot_collision_geoms(model, joints) == []  # (no contacts: group 3 names them)
    design = mujoco_arm_design(
        model, frame_skip=10, max_joint_speed=1.0,
        robot_geoms=[g for g in geoms if model.body_parentid[model.geom_bodyid[g]] > 0],
    )  # fmt: skip
    assert design.uncertified
    assert all(refusal_kind(r) == "method" for r in design.uncertified)
