"""TorqueArmReach's region: the physics refusals under gravity, checked on the true plant."""

from __future__ import annotations

import numpy as np
import pytest

from safe_envs.errors import refusal_kind
from safe_envs.torque_arm import TorqueArmReachEnv
from safe_envs.torque_arm.region import _fall_time


def _policies(env: TorqueArmReachEnv, rng: np.random.Generator, start: np.ndarray, sign: float):
    """Torques that try to hold the arm up: full torque, clipped gravity hold, PD, random.

    ``sign`` 1 for the arm along ``+x`` (lifting is positive torque), -1 along ``-x``.
    """
    dyn, tau = env.dynamics, np.asarray(env.max_torque)
    n = env.n_links
    yield lambda q, qd: sign * tau
    yield lambda q, qd: np.clip(dyn.bias(q, np.zeros(n)), -tau, tau)
    yield lambda q, qd: np.clip(dyn.bias(q, qd) - 50.0 * (q - start) - 20.0 * qd, -tau, tau)
    for _ in range(3):
        u = rng.uniform(0.5, 1.0, n)
        yield lambda q, qd, u=u: sign * u * tau


@pytest.mark.parametrize(
    "kwargs, joints",
    [
        ({"gravity": 9.81}, [0]),
        ({"gravity": 20.0}, [0, 1]),
        ({"gravity": 9.81, "n_links": 4}, [0]),
        ({"gravity": 9.81, "mass_model": "point", "joint_friction": 1.0}, [0]),
        ({"gravity": 20.0, "armature": 0.0, "torque_noise": 0.5}, [0, 1]),
    ],
)
def test_the_horizontal_arm_overspeeds_within_the_predicted_time(kwargs, joints) -> None:
    env = TorqueArmReachEnv(**kwargs)
    d = env.design
    times = [_fall_time(d, i) for i in range(d.n)]
    assert [i for i, t in enumerate(times) if t is not None] == joints
    physics = [r for r in env.uncertified if refusal_kind(r) == "physics"]
    assert len(physics) == len(joints)
    assert all("witness: the arm stretched horizontally at rest" in r for r in physics)
    deadline = min(t for t in times if t is not None)
    rng = np.random.default_rng(0)
    h = 1e-3
    for sign in (1.0, -1.0):  # along +x, and its mirror image along -x
        start = np.zeros(d.n)
        start[0] = 0.0 if sign > 0 else np.pi
        for policy in _policies(env, rng, start, sign):
            q, qd = start.copy(), np.zeros(d.n)
            fastest = 0.0
            for _ in range(int(np.ceil(deadline / h))):
                q, qd = env.dynamics.step(q, qd, policy(q, qd), h)
                fastest = max(fastest, float(np.max(np.abs(qd))))
                if fastest > env.max_joint_speed:
                    break
            assert fastest > env.max_joint_speed, (kwargs, sign)


@pytest.mark.parametrize(
    "kwargs",
    [{"gravity": 3.0}, {"gravity": 3.0, "n_links": 5}, {"gravity": 9.81, "joint_friction": 100.0}],
)
def test_no_physics_refusal_where_the_torques_hold_the_arm(kwargs) -> None:
    env = TorqueArmReachEnv(**kwargs)
    d = env.design
    assert all(_fall_time(d, i) is None for i in range(d.n))
    assert not any(refusal_kind(r) == "physics" for r in env.uncertified)
    if kwargs.get("joint_friction", 0.0) < 100.0:  # statically held: tau = N(q) at every pose
        rng = np.random.default_rng(1)
        q = rng.uniform(-np.pi, np.pi, (2000, d.n))
        hold = env.dynamics.bias(q, np.zeros_like(q))
        assert np.all(np.abs(hold) <= np.asarray(env.max_torque))
