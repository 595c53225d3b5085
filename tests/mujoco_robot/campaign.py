"""What the MuJoCo campaigns count each step, from the true state (MuJoCo's distance)."""

from __future__ import annotations

from typing import Any

import numpy as np

from safe_envs.spec import SafetySpec


def tally(counts: dict[str, int], info: dict[str, Any], spec: SafetySpec, shielded: bool) -> bool:
    """Count a collision (MuJoCo's ``clearance < 0``) and a shield action out of the box."""
    collided = bool(info["clearance"] < 0.0)
    counts["collisions"] += int(collided)
    if shielded:
        u = np.asarray(info["shield"]["safe_action"])
        inside = (np.all(np.isfinite(u)) and np.all(u >= spec.action_low - 1e-12)
                  and np.all(u <= spec.action_high + 1e-12))  # fmt: skip
        counts["out_of_box"] += int(not inside)
    return collided
