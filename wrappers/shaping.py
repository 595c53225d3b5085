r"""Potential-based reward shaping from the env's task Lyapunov function.

Ng, Harada and Russell (1999): adding

    F(s, s') = gamma Phi(s') - Phi(s)

to every reward leaves the optimal policies of the discounted problem
unchanged, for any potential ``Phi`` of the state (the discounted sum of the
``F`` telescopes to ``-Phi(s_0)`` plus a vanishing tail, the same for every
policy). The potential here comes from the env's declared interface: its task
Lyapunov function ``V`` (``env.unwrapped.safety.lyapunov``, the CLF of chapter
9.3.3, zero on the goal) at the true state, ``Phi(x) = -w V(x)``, so moving
toward the goal pays ``w (V(x) - gamma V(x'))`` at once instead of only
through later rewards.

A terminal state (``terminated``) has ``Phi = 0`` (Grzes 2017: otherwise the
shaping changes which policies are optimal in episodic tasks); a time-limit
truncation is not terminal (the learner bootstraps there) and keeps
``Phi(s')``. ``gamma`` must be the learner's discount.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from safe_envs.errors import ConfigurationError, check_range, strict_keywords
from safe_envs.interface import check_env, plant_with_spec

__all__ = ["PotentialShapingWrapper"]


class PotentialShapingWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """``r + gamma Phi(x') - Phi(x)`` with ``Phi = -weight V`` (the task Lyapunov function).

    Args:
        env: an env whose ``unwrapped.safety`` (a :class:`~safe_envs.spec.SafetySpec`)
            has a ``lyapunov`` and whose ``unwrapped.state`` is the true state.
        gamma: the learner's discount, in ``(0, 1]``.
        weight: ``w > 0``, in reward units per unit of ``V``.

    ``info["shaping"]`` is the step's ``F`` (the env's own reward is
    ``reward - info["shaping"]``). The spec is read at every reset (ArmReach
    draws a new target each episode), so ``Phi`` is the episode's own.

    Example:
        >>> import gymnasium as gym, safe_envs
        >>> from wrappers import PotentialShapingWrapper
        >>> env = PotentialShapingWrapper(gym.make("safe_envs/ArmReach-v0"), gamma=0.99)
        >>> _ = env.reset(seed=0)
        >>> _, r, _, _, info = env.step(env.action_space.sample())
        >>> bool(abs(r - info["shaping"] - (info["reward_dist"] + info["reward_ctrl"])) < 1e-9)
        True
    """

    @strict_keywords
    def __init__(self, env: gym.Env, gamma: float, weight: float = 1.0) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, gamma=gamma, weight=weight)
        check_env("PotentialShapingWrapper", env)
        gym.Wrapper.__init__(self, env)
        self.gamma = check_range("gamma", gamma, 0.0, 1.0, low_inclusive=False)
        self.weight = check_range(
            "weight", weight, 0.0, float("inf"), low_inclusive=False, high_inclusive=False
        )
        self._plant: Any = plant_with_spec(
            env,
            "potential shaping reads the true state and the SafetySpec's task Lyapunov function",
        )
        self._phi: float | None = None

    def potential(self) -> float:
        """``Phi(x) = -weight V(x)`` at the plant's current state and the current spec."""
        lyapunov = self._plant.safety.lyapunov
        if lyapunov is None:
            raise ConfigurationError(
                f"{type(self._plant).__name__}'s SafetySpec declares no task Lyapunov function "
                "(spec.lyapunov): potential shaping needs one"
            )
        return -self.weight * float(lyapunov.V(self._plant.state))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset and evaluate the start state's potential."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._phi = self.potential()
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """The env's step with ``F = gamma Phi(x') - Phi(x)`` added to its reward."""
        if self._phi is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        phi_next = 0.0 if terminated else self.potential()
        shaping = self.gamma * phi_next - self._phi
        self._phi = phi_next
        info["shaping"] = shaping
        return obs, float(reward) + shaping, terminated, truncated, info
