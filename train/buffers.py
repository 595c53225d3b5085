"""A replay buffer that stores the action the plant executed, not the one the agent proposed.

With a shield in the loop an off-policy learner can store either action:

* ``proposed`` (SB3's default): the agent learns ``Q(s, a_proposed)``, i.e. the
  value of *asking* for ``a`` behind the shield; the shield is part of the
  environment. Consistent for any algorithm, but the agent never sees why its
  action was changed.
* ``executed``: the agent learns from what really happened, ``(s, a_safe, r, s')``,
  a clean transition of the plant; its actor is pulled toward the safe set, so
  it relies less on the shield, but the stored action is not one its policy
  chose (off-policy algorithms tolerate this; on-policy ones do not, so
  ``train`` refuses it for PPO and A2C).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer

__all__ = ["ExecutedActionReplayBuffer"]


class ExecutedActionReplayBuffer(ReplayBuffer):
    """Replace each stored action by ``info["shield"]["safe_action"]`` (in the buffer's scale)."""

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store the transition with the executed action."""
        action = np.array(action, copy=True)
        low, high = self.action_space.low, self.action_space.high  # type: ignore[attr-defined]
        for i, info in enumerate(infos):
            shield = info.get("shield")
            if shield is not None:
                safe = np.asarray(shield["safe_action"], dtype=np.float64)
                action[i] = 2.0 * (safe - low) / (high - low) - 1.0  # SB3 stores scaled actions
        super().add(obs, next_obs, action, reward, done, infos)
