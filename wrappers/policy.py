"""Deploy any policy behind a shield: a callable or a Stable-Baselines3 model.

A policy maps observations to actions, but a shield needs the plant's true
state and its specification, so :class:`SafePolicy` takes where to read them
from (``state_fn``, ``spec_fn``) or, most simply, the environment itself
(:meth:`SafePolicy.for_env`). SB3 is never imported here: a model is anything with
a ``predict`` method (:func:`train.agents.zoo_policy` deploys a shipped agent of
:mod:`wrappers.zoo` this way).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from safe_envs.errors import ConfigurationTypeError
from safe_envs.interface import check_env, plant_with_spec
from safe_envs.spec import Array, SafetySpec
from wrappers.filter import FilterResult
from wrappers.registry import Shield, check_shield, make_shield, refuse_uncertified_env

__all__ = ["SafePolicy"]


class SafePolicy:
    """A policy whose every action is filtered at the plant's true state.

    Args:
        policy: ``policy(obs) -> action``, or an object with SB3's
            ``predict(obs, state=None, episode_start=None, deterministic=False)``.
        state_fn: returns the current true state ``x``.
        spec_fn: returns the current :class:`~safe_envs.spec.SafetySpec`
            (called each step; the shield is rebuilt only when it changes).
        shield: a registered shield name or a factory ``spec -> shield``.
        **filter_options: passed to the shield.

    The policy, the two readers, the shield's name and its options are checked here
    (:func:`wrappers.registry.check_shield`); the shield is built from the first spec.

    ``predict`` has SB3's signature and returns ``(safe_action, state)``;
    calling the object returns the safe action only. ``last_result`` keeps the
    last :class:`~wrappers.filter.FilterResult`.

    Example:
        >>> import gymnasium as gym, numpy as np, safe_envs
        >>> from wrappers import SafePolicy
        >>> env = gym.make("safe_envs/AdaptiveCruise-v0")
        >>> obs, _ = env.reset(seed=0)
        >>> pi = SafePolicy.for_env(lambda o: np.ones(1), env)
        >>> action, _ = pi.predict(obs)
        >>> action.shape
        (1,)
    """

    def __init__(
        self,
        policy: Any,
        state_fn: Callable[[], Array],
        spec_fn: Callable[[], SafetySpec],
        shield: str | Any = "cbf",
        **filter_options: Any,
    ) -> None:
        if not (callable(policy) or hasattr(policy, "predict")):
            raise ConfigurationTypeError(
                f"SafePolicy: policy must be callable or have a predict method, got "
                f"{type(policy).__name__}"
            )
        for name, fn, what in (("state_fn", state_fn, "state"), ("spec_fn", spec_fn, "SafetySpec")):
            if not callable(fn):
                raise ConfigurationTypeError(
                    f"SafePolicy: {name} must be a callable () -> the current {what}, got "
                    f"{type(fn).__name__} (SafePolicy.for_env(policy, env) reads both from env)"
                )
        check_shield(shield, filter_options, owner="SafePolicy", also=("shield",))
        self.policy = policy
        self.state_fn = state_fn
        self.spec_fn = spec_fn
        self._factory = shield
        self._options = filter_options
        self._spec: SafetySpec | None = None
        self.shield: Shield | None = None
        self.last_result: FilterResult | None = None

    @classmethod
    def for_env(cls, policy: Any, env: gym.Env, **kwargs: Any) -> SafePolicy:
        """Read the state and specification from ``env.unwrapped`` (checked to expose them)."""
        check_env("SafePolicy.for_env", env)
        base = plant_with_spec(env, "SafePolicy reads the true state and the SafetySpec")
        built = cls(policy, lambda: base.state, lambda: base.safety, **kwargs)
        refuse_uncertified_env("SafePolicy.for_env", base, built._factory, built._options)
        return built

    def _current_shield(self) -> Shield:
        spec = self.spec_fn()
        if spec is not self._spec or self.shield is None:
            self.shield = make_shield(self._factory, spec, **self._options)
            self._spec = spec
        return self.shield

    def proposed_action(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[Array, Any]:
        """The wrapped policy's own action (before the shield)."""
        if hasattr(self.policy, "predict"):
            action, state = self.policy.predict(
                observation, state=state, episode_start=episode_start, deterministic=deterministic
            )
        else:
            action = self.policy(observation)
        return np.asarray(action), state

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[Array, Any]:
        """SB3-compatible: the filtered action and the recurrent state (passed through)."""
        action, state = self.proposed_action(observation, state, episode_start, deterministic)
        result = self._current_shield().filter(self.state_fn(), action.reshape(-1))
        self.last_result = result
        return result.action.reshape(action.shape), state

    def __call__(self, observation: Any) -> Array:
        """The filtered action for one observation."""
        return self.predict(observation, deterministic=True)[0]
