"""The algorithm table: every ``--algo`` name and the Stable-Baselines3 class that trains it.

SB3 (and, for the Lagrangian algorithms, :mod:`train.lagrangian` with torch) is
imported only when :func:`algo_class` is called, so the names can be listed and
checked without them.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ALGOS", "LAGRANGIAN", "OFF_POLICY", "algo_class"]

ALGOS = ("ppo", "sac", "td3", "a2c", "ddpg", "ppo_lag", "sac_lag")
#: the Lagrangian algorithms (:mod:`train.lagrangian`): constrained RL on ``info["cost"]``
#: with ``--cost-limit``
LAGRANGIAN = ("ppo_lag", "sac_lag")
#: the algorithms that learn from a replay buffer
OFF_POLICY = ("sac", "td3", "ddpg", "sac_lag")


def algo_class(algo: str) -> Any:
    """The Stable-Baselines3 class of ``algo`` (one of ``ALGOS``)."""
    import stable_baselines3 as sb3

    if algo in LAGRANGIAN:
        from train.lagrangian import PPOLagrangian, SACLagrangian

        return {"ppo_lag": PPOLagrangian, "sac_lag": SACLagrangian}[algo]
    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3, "a2c": sb3.A2C, "ddpg": sb3.DDPG}[algo]
