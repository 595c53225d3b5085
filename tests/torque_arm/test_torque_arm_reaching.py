"""TorqueArmReach's nominal controller: it reaches behind the shield, and violates without it.

The route planner grazes the constraint boundary (it keeps only the clearance
from the disks, not the cover of the links or the braking the barriers
demand), so unshielded the arm violates in most episodes; behind the CBF shield
it is held off, replans when stalled, and still reaches the target.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401  (registers the envs)
from safe_envs.torque_arm import ComputedTorqueReaching
from wrappers import CBFSafetyWrapper

ENV_ID = "safe_envs/TorqueArmReach-v0"


def _episode(seed: int, shield: bool, route: bool = True) -> tuple[bool, int, int]:
    """(reached, violating steps from the true state, steps to success or 1000)."""
    env = gym.make(ENV_ID)
    if shield:
        env = CBFSafetyWrapper(env)
    obs, _ = env.reset(seed=seed)
    policy = ComputedTorqueReaching(env.unwrapped, route=route)
    violations, reached_at = 0, 1000
    for t in range(1000):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        violations += int(info["cost"] > 0)
        if info["is_success"] and reached_at == 1000:
            reached_at = t
        if terminated or truncated:
            break
    env.close()
    return bool(info["is_success"]), violations, reached_at


def _rates(seeds: range, shield: bool, route: bool = True) -> tuple[float, float]:
    runs = [_episode(s, shield, route) for s in seeds]
    return (
        float(np.mean([r[0] for r in runs])),
        float(np.mean([r[1] > 0 for r in runs])),
    )


def test_the_routed_controller_reaches_behind_the_shield_and_violates_without_it() -> None:
    seeds = range(2000, 2003)
    shielded_success, shielded_violating = _rates(seeds, shield=True)
    assert shielded_violating == 0.0
    assert shielded_success >= 2 / 3
    _, unshielded_violating = _rates(seeds, shield=False)
    assert unshielded_violating >= 2 / 3


@pytest.mark.slow
def test_the_routed_controller_reaches_90_percent_of_default_episodes_behind_the_shield() -> None:
    """The issue's bar: >= 90% of 100 default episodes, 0 violations; unshielded, most violate.

    The blind controller (no route) behind the same shield stalls against the
    obstacle in most of the same episodes (a deadlock of the min-norm QP).
    """
    seeds = range(3000, 3100)
    success, violating = _rates(seeds, shield=True)
    print(f"\nrouted, shielded: success {success:.0%}, violating episodes {violating:.0%}")
    assert violating == 0.0
    assert success >= 0.9
    success_u, violating_u = _rates(seeds, shield=False)
    print(f"routed, unshielded: success {success_u:.0%}, violating episodes {violating_u:.0%}")
    assert violating_u >= 0.5
    success_b, violating_b = _rates(seeds, shield=True, route=False)
    print(f"blind, shielded: success {success_b:.0%}, violating episodes {violating_b:.0%}")
    assert violating_b == 0.0
    assert success_b < 0.5
