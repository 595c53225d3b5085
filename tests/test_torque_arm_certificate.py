"""TorqueArmReach's certificate at a singular contact: where the sampled-data rows cannot hold.

The arm of the default configuration stretched out (``q = 0``) and at rest, its tip
touching the inflated cover circle of an obstacle whose centre lies on the arm's line
just beyond the reach. The state is in the certified set ``S`` (every barrier and
constraint ``>= 0``) and the layout is accepted, yet the tip's HOCBF row has ``L_g psi
= 0`` (a stretched chain cannot accelerate its tip along itself) and ``L_f psi = 0``
(at rest, no gravity), so with the sampled-data margin it asks ``0 >= M dt / 2 > 0``:
no gain, period or torque limit makes it feasible (``TorqueArmReachEnv``, "Safety",
step 4). The plant itself is safe there, and the shield keeps it so by its braking
fallback (which, from rest, holds the arm where it is: the rows stay infeasible and the
shield falls back at every step).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401
from safe_envs.torque_arm import TorqueArmReachEnv
from tests.arm_testing import proposal
from wrappers import CBFSafetyWrapper, SafetyFilter
from wrappers.certify import _constraints_met, _jointly_feasible, _rows

ENV = "safe_envs/TorqueArmReach-v0"
RADIUS, CLEARANCE = 0.2, 0.05  # the obstacle's radius; the env's default clearance


def _tangent_obstacle(gap: float = 1e-6) -> tuple[float, float, float]:
    """An obstacle on the x axis whose tip cover circle the stretched default arm touches."""
    half = 1.0 / (2 * 4)  # the tip's chord half-spacing: a 1 m link, 4 cover points
    cover = math.sqrt((RADIUS + CLEARANCE) ** 2 + half**2)
    return (3.0 + cover + gap, 0.0, RADIUS)


def _contact(dt: float = 0.01) -> tuple[TorqueArmReachEnv, np.ndarray]:
    env = gym.make(ENV, obstacles=[_tangent_obstacle()], dt=dt).unwrapped
    assert isinstance(env, TorqueArmReachEnv)
    env.reset(seed=0, options={"joint_angles": [0.0, 0.0, 0.0]})
    return env, np.zeros((1, 6))


def test_a_singular_contact_is_certified_and_the_shield_keeps_it_safe() -> None:
    env, x = _contact()
    spec = env.safety
    values, grads = spec.barrier_values_and_grads(x)
    assert np.all(values >= 0.0) and _constraints_met(spec, x)[0]  # in S
    tip = [b.name for b in spec.barriers].index("link2@1.00_obstacle0")
    assert values[0, tip] < 1e-5  # on the boundary psi = 0
    lg = grads[0, tip] @ spec.g(x[0])
    assert np.abs(lg).max() < 1e-12  # L_g psi = 0: no torque moves the tip along the arm
    wrapped = CBFSafetyWrapper(gym.make(ENV, obstacles=[_tangent_obstacle()]))
    base = wrapped.unwrapped
    rng = np.random.default_rng(0)
    for kind in ("adversarial", "full", "random"):
        wrapped.reset(seed=0, options={"joint_angles": [0.0, 0.0, 0.0]})
        for _ in range(100):
            _, _, _, _, info = wrapped.step(proposal(kind, base, rng))
            assert info["cost"] == 0.0, (kind, info["min_constraint"])


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="known gap of the certificate: L_g psi = L_f psi = 0 at the singular contact while "
    "the sampled-data margin M dt / 2 > 0 (TorqueArmReachEnv, Safety, step 4); closing it "
    "needs a different sampled-data condition for the HOCBF rows",
)
@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_the_rows_are_feasible_at_a_singular_contact(dt: float) -> None:
    env, x = _contact(dt)
    spec = env.safety
    _, G, b = _rows(SafetyFilter(spec, sampled_data=True, robust=True), x)
    assert _jointly_feasible(spec, x, G, b)[0]
