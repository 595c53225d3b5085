"""A spec built from a MuJoCo model: its dynamics, rows and cover against MuJoCo itself."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from safe_envs.errors import SpecificationError  # noqa: E402
from safe_envs.mujoco_robot.build import mujoco_safety_spec  # noqa: E402
from safe_envs.mujoco_robot.cover import enclosing_capsule, keep_out_from_geom  # noqa: E402
from safe_envs.mujoco_robot.design import mujoco_arm_design  # noqa: E402
from safe_envs.mujoco_robot.model import (  # noqa: E402
    MujocoDynamics,
    controlled_joints,
    read_actuators,
)
from safe_envs.mujoco_robot.plant import robot_collision_geoms  # noqa: E402
from tests.mujoco_robot.models import TWO_LINK  # noqa: E402


@pytest.fixture(scope="module")
def two_link():
    model = mujoco.MjModel.from_xml_string(TWO_LINK)
    ids = controlled_joints(model)
    design = mujoco_arm_design(
        model, frame_skip=10, max_joint_speed=1.5, robot_geoms=robot_collision_geoms(model, ids),
        spacing=0.05,
    )  # fmt: skip
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    keep = [keep_out_from_geom(model, data, model.geom(name).id, 0.01, 0.05)
            for name in ("ball", "crate")]  # fmt: skip
    spec = mujoco_safety_spec(design, keep, np.array([0.3, -0.4, 0.0, 0.0]))
    return model, design, spec


def _states(rng, count):
    return np.concatenate(
        [rng.uniform(-2.4, 2.4, (count, 2)), rng.uniform(-1.5, 1.5, (count, 2))], axis=1
    )


def test_dynamics_are_mujocos_to_1e9(two_link):
    """f + g u is mj_forward's qacc (no constraint active) at random states and controls."""
    model, design, spec = two_link
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    worst = 0.0
    for x in _states(rng, 300):
        u = rng.uniform(spec.action_low, spec.action_high)
        data.qpos[:], data.qvel[:], data.ctrl[:] = x[:2], x[2:], u
        mujoco.mj_forward(model, data)
        xdot = spec.f(x) + spec.g(x) @ u
        assert np.array_equal(xdot[:2], x[2:])
        worst = max(worst, float(np.max(np.abs(xdot[2:] - data.qacc))))
    assert worst <= 1e-9


def test_fused_terms_are_the_generic_composition(two_link):
    """The one-pass terms equal each row's h, grad and rate bound composed generically."""
    _, _, spec = two_link
    rng = np.random.default_rng(1)
    for x in _states(rng, 40):
        fast = spec.barrier_terms(x)
        slow = spec.barrier_terms(x, generic=True)
        for a, b in zip(fast, slow, strict=True):
            a, b = np.asarray(a, float), np.asarray(b, float)
            assert np.allclose(a, b, rtol=1e-9, atol=1e-9 * (1 + np.max(np.abs(b))))


def test_gradients_are_central_differences(two_link):
    """Every row's gradient (from mj_jacDot at unit velocities) against central differences."""
    _, _, spec = two_link
    rng = np.random.default_rng(2)
    eps = 1e-6
    for x in _states(rng, 10):
        values, grads = spec.stacked_barriers(x)
        fd = np.zeros_like(grads)
        for i in range(x.size):
            e = np.zeros_like(x)
            e[i] = eps
            fd[:, i] = (spec.stacked_barriers(x + e)[0] - spec.stacked_barriers(x - e)[0]) / (
                2 * eps
            )
        assert np.allclose(grads, fd, rtol=1e-5, atol=1e-6)


def test_cover_implies_mujocos_clearance(two_link):
    """Where every cover clearance c >= 0, MuJoCo's own distance to each keep-out is >= 0.01."""
    model, design, spec = two_link
    data = mujoco.MjData(model)
    geoms = robot_collision_geoms(model, design.dynamics.joint_ids)
    keep = [model.geom("ball").id, model.geom("crate").id]
    rng = np.random.default_rng(3)
    checked = 0
    for x in _states(rng, 3000):
        if np.all(spec.constraint_values(x)[: len(spec.constraints) - 6] >= 0.0):
            data.qpos[:] = x[:2]
            mujoco.mj_kinematics(model, data)
            for g in geoms:
                for k in keep:
                    assert mujoco.mj_geomDistance(model, data, g, k, 10.0, None) >= 0.01 - 1e-9
            checked += 1
    assert checked > 500


@pytest.mark.parametrize("kind", ["sphere", "capsule", "box", "cylinder", "ellipsoid"])
def test_enclosing_capsule_holds_the_geom(kind):
    """Points sampled on the geom's surface lie in its enclosing capsule."""
    size = {"sphere": "0.1", "capsule": "0.05 0.2", "box": "0.1 0.05 0.3",
            "cylinder": "0.07 0.15", "ellipsoid": "0.1 0.2 0.05"}[kind]  # fmt: skip
    model = mujoco.MjModel.from_xml_string(
        f'<mujoco><worldbody><body><joint/><geom type="{kind}" size="{size}" pos="0.1 0.2 0" '
        'euler="0.3 0.5 0.1"/></body></worldbody></mujoco>'
    )
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    a, b, rho = enclosing_capsule(model, 0)
    rng = np.random.default_rng(4)
    local = _surface_points(kind, np.array([float(v) for v in size.split()]), rng)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[0])
    pts = model.geom_pos[0] + local @ rot.reshape(3, 3).T
    seg = b - a
    t = np.clip(((pts - a) @ seg) / max(seg @ seg, 1e-300), 0.0, 1.0)
    dist = np.linalg.norm(pts - (a + t[:, None] * seg), axis=1)
    assert np.all(dist <= rho + 1e-12)


def _surface_points(kind, size, rng):
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if kind == "sphere":
        return size[0] * u
    if kind == "ellipsoid":
        return size * u
    if kind == "box":
        return rng.choice([-1.0, 1.0], (4000, 3)) * size
    radial = u[:, :2] / np.linalg.norm(u[:, :2], axis=1, keepdims=True) * size[0]
    z = rng.uniform(-size[1], size[1], 4000)
    pts = np.column_stack([radial, z])
    if kind == "capsule":
        caps = size[0] * u + np.where(u[:, 2:] > 0, 1.0, -1.0) * np.array([0, 0, size[1]])
        pts = np.vstack([pts, caps])
    return pts


def test_a_servo_with_a_force_clamp_is_refused_by_name():
    """A force-limited position servo is not control-affine: refused, method: named."""
    model = mujoco.MjModel.from_xml_string(
        TWO_LINK.replace('<position joint="elbow" kp="20" kv="1" ctrlrange="-2 2"/>',
                         '<position joint="elbow" kp="20" ctrlrange="-2 2" forcerange="-5 5"/>')
    )  # fmt: skip
    ids = controlled_joints(model)
    with pytest.raises(SpecificationError, match=r"a force-limited servo\); method:"):
        read_actuators(model, ids)


def test_dynamics_refuse_a_joint_coupled_to_the_rest():
    """Controlling the elbow alone leaves the shoulder out: coupled in M, refused."""
    from safe_envs.mujoco_robot.model import ActuatorMap

    model = mujoco.MjModel.from_xml_string(TWO_LINK)
    elbow = ActuatorMap((1,), np.array([[20.0]]), np.array([-2.0]), np.array([2.0]), ("elbow",))
    with pytest.raises(SpecificationError, match="coupled in the mass matrix"):
        MujocoDynamics(model, controlled_joints(model, ["elbow"]), elbow)
