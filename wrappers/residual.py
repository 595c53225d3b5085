r"""Residual policies: an agent learns a correction to a base controller, behind the shield.

The agent's action ``a`` in ``[-1, 1]^m`` is added to a base controller's
action ``u_base(o)`` (the env's nominal controller, or the CLF-CBF QP of
eq. 9.34 centred at it), scaled to the action box and clipped to it:

    u = clip(u_base(o) + s (u_max - u_min) / 2 * a,  u_min, u_max)

with the *residual scale* ``s`` in ``(0, 2]`` (``s = 1``: the residual spans
half the box either way; ``s = 2``: any action of the box is reachable from any
base action). For the package's envs the box is ``[-1, 1]^m``, so
``u = clip(u_base + s a, -1, 1)``. The agent starts where the base controller
is (``a = 0``) and only has to learn what the base gets wrong; a safety filter
still has the last word: :class:`ResidualPolicyWrapper` goes *outside* the
shield, so the shield filters ``u`` (chapter eq. 9.33 with ``u_ref = u``) and
the plant receives only the shield's action::

    env = ResidualPolicyWrapper(CBFSafetyWrapper(gym.make("safe_envs/ArmReach-v0")))

(the shield refuses it the other way round: :class:`ResidualPolicyWrapper` is
an action wrapper, and nothing may change an action between the shield and
the plant). A trained residual agent is deployed with the same composition,
:class:`ResidualPolicy`, which :mod:`eval` uses for run folders trained with a
base.

Generic: the base is reached through the env's declared interface only
(``env.unwrapped.nominal_policy()``; for ``clf_cbf`` also ``safety`` and
``state``) and the action space.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safe_envs.errors import (
    ConfigurationError,
    ConfigurationTypeError,
    check_bool,
    check_choice,
    check_range,
    strict_keywords,
)
from safe_envs.interface import check_env
from safe_envs.spec import Array

__all__ = [
    "POLICY_BASES",
    "ClfCbfBase",
    "ResidualPolicy",
    "ResidualPolicyWrapper",
    "make_policy_base",
    "residual_action",
]

#: the base controllers by name (``--policy-base`` of ``python -m train``; ``none`` there: no base)
POLICY_BASES = ("nominal", "clf_cbf")

#: the largest residual scale: ``2`` already reaches every action of the box from any base
MAX_RESIDUAL_SCALE = 2.0


def _box_bounds(space: Any, what: str) -> tuple[Array, Array]:
    if not isinstance(space, spaces.Box):
        raise ConfigurationError(
            f"{what} needs a Box action space, got {type(space).__name__}: a residual is added "
            "to a continuous action"
        )
    low = np.asarray(space.low, dtype=np.float64)
    high = np.asarray(space.high, dtype=np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ConfigurationError(
            f"{what} needs finite action bounds (the residual is scaled to the box), got "
            f"low={low.tolist()}, high={high.tolist()}"
        )
    return low, high


def _check_scale(residual_scale: float) -> float:
    return check_range(
        "residual_scale", residual_scale, 0.0, MAX_RESIDUAL_SCALE, low_inclusive=False
    )


def residual_action(
    base_action: Array, residual: Array, residual_scale: float, low: Array, high: Array
) -> Array:
    """``clip(u_base + s (high - low) / 2 * a, low, high)`` (the module docstring's equation).

    A non-finite ``u_base`` or ``a`` gives a non-finite action, which a shield
    replaces by its backup (the design's rule for a policy's bad action).
    """
    half = 0.5 * (high - low)
    u = np.asarray(base_action, dtype=np.float64) + residual_scale * half * np.asarray(
        residual, dtype=np.float64
    )
    return np.clip(u, low, high)


class ClfCbfBase:
    """The CLF-CBF QP of eq. 9.34 centred at the nominal action, as an ``obs -> action`` base.

    Reads the true state and the episode's spec from ``env.unwrapped`` (the spec
    may change at each reset: the controller is rebuilt when it does). The
    same controller ``python -m eval --policy clf_cbf`` runs.
    """

    def __init__(self, env: gym.Env, nominal: Callable[[Array], Array] | None = None) -> None:
        from safe_envs.nominal import nominal_policy

        self._plant: Any = env.unwrapped
        self._nominal = nominal if nominal is not None else nominal_policy(env)
        self._spec: Any = None
        self._controller: Any = None

    def __call__(self, obs: Array) -> Array:
        """The QP's action at the plant's current state for the nominal action of ``obs``."""
        from wrappers.clf import CLFCBFController

        spec = self._plant.safety
        if spec is not self._spec or self._controller is None:
            self._spec, self._controller = spec, CLFCBFController(spec)
        u_ref = np.asarray(self._nominal(obs), dtype=np.float64).reshape(-1)
        return self._controller.filter(self._plant.state, u_ref).action

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.update(_spec=None, _controller=None)  # closures over the env: rebuilt on demand
        return state


def make_policy_base(env: gym.Env, name: str) -> Callable[[Array], Array]:
    """The base controller ``name`` (one of :data:`POLICY_BASES`) of ``env`` (may be wrapped).

    ``nominal``: ``env.unwrapped.nominal_policy()``; ``clf_cbf``: :class:`ClfCbfBase`.
    """
    from safe_envs.nominal import nominal_policy

    check_choice("policy_base", name, POLICY_BASES)
    try:
        nominal = nominal_policy(env)
    except (TypeError, NotImplementedError) as exc:
        raise ConfigurationError(
            f"policy base {name!r} needs the env's nominal controller: {exc}"
        ) from None
    if name == "nominal":
        return nominal
    return ClfCbfBase(env, nominal)


class ResidualPolicy:
    """Deploy a residual agent: ``obs -> clip(u_base(obs) + s half * agent(obs), low, high)``.

    Args:
        agent: ``agent(obs) -> a`` or an object with SB3's ``predict`` (called
            with ``deterministic``).
        base: ``base(obs) -> u_base`` (e.g. :func:`make_policy_base`).
        residual_scale: ``s`` in ``(0, 2]``.
        action_space: the plant's Box action space (its bounds scale and clip).
        deterministic: passed to ``agent.predict``.

    Calling it gives the action the plant's shield should filter; wrap it in
    :class:`~wrappers.SafePolicy` to filter it too.
    """

    @strict_keywords
    def __init__(
        self,
        agent: Any,
        base: Callable[[Array], Array],
        residual_scale: float,
        action_space: Any,
        deterministic: bool = True,
    ) -> None:
        if not (callable(agent) or hasattr(agent, "predict")):
            raise ConfigurationTypeError(
                f"ResidualPolicy: agent must be callable or have a predict method, got "
                f"{type(agent).__name__}"
            )
        if not callable(base):
            raise ConfigurationTypeError(
                f"ResidualPolicy: base must be a callable obs -> action, got {base!r} "
                "(make_policy_base(env, name) builds a named one)"
            )
        self.agent, self.base = agent, base
        self.residual_scale = _check_scale(residual_scale)
        self._low, self._high = _box_bounds(action_space, "ResidualPolicy")
        self.deterministic = check_bool("deterministic", deterministic)

    def residual(self, obs: Array) -> Array:
        """The agent's own action ``a`` for ``obs``."""
        if hasattr(self.agent, "predict"):
            return np.asarray(self.agent.predict(obs, deterministic=self.deterministic)[0])
        return np.asarray(self.agent(obs))

    def __call__(self, obs: Array) -> Array:
        """The composed action ``u`` for one observation."""
        a = self.residual(obs).reshape(self._low.shape)
        return residual_action(self.base(obs), a, self.residual_scale, self._low, self._high)


class ResidualPolicyWrapper(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """The agent acts in ``[-1, 1]^m``; the wrapped env receives ``u = clip(u_base + s half a)``.

    Args:
        env: the env, usually shielded (``CBFSafetyWrapper(env)``); its action space
            must be a Box with finite bounds.
        base: a name of :data:`POLICY_BASES` (``"nominal"``, the default, or
            ``"clf_cbf"``), or a callable ``obs -> action`` in the env's units.
        residual_scale: ``s`` in ``(0, 2]`` (module docstring).
        residual_penalty: ``c >= 0``; the reward becomes ``r - c ||a||^2`` (the residual's
            analogue of the shield's correction penalty: where the return does not depend on
            ``a``, e.g. where the composed action is clipped to the box, it pulls the agent
            back to its base instead of letting it drift).

    The base sees the observation the wrapped env returned last (so put this
    wrapper directly around the plant or its shield, below any observation
    wrapper). ``info["residual"]`` holds ``base_action``, ``residual`` (the
    agent's ``a``) and ``action`` (the ``u`` sent on, which a shield may still
    change: its ``info["shield"]["safe_action"]`` is what the plant received).
    Pickling (subprocess vector envs) drops a base given by name and rebuilds it
    from the unpickled env.

    Example:
        >>> import gymnasium as gym, numpy as np, safe_envs
        >>> from wrappers import CBFSafetyWrapper, ResidualPolicyWrapper
        >>> env = ResidualPolicyWrapper(CBFSafetyWrapper(gym.make("safe_envs/ArmReach-v0")))
        >>> _ = env.reset(seed=0)
        >>> _, _, _, _, info = env.step(np.zeros(3))  # a = 0: the nominal action, shielded
        >>> bool(np.allclose(info["residual"]["action"], info["residual"]["base_action"]))
        True
    """

    @strict_keywords
    def __init__(
        self,
        env: gym.Env,
        base: str | Callable[[Array], Array] = "nominal",
        residual_scale: float = 0.5,
        residual_penalty: float = 0.0,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, base=base, residual_scale=residual_scale, residual_penalty=residual_penalty
        )
        check_env("ResidualPolicyWrapper", env)
        gym.ActionWrapper.__init__(self, env)
        self._low, self._high = _box_bounds(env.action_space, "ResidualPolicyWrapper")
        self.residual_scale = _check_scale(residual_scale)
        self.residual_penalty = check_range("residual_penalty", residual_penalty, 0.0)
        if isinstance(base, str):
            self.base_name: str = base
            self._base = make_policy_base(env, base)
        elif callable(base):
            self.base_name = getattr(base, "__name__", type(base).__name__)
            self._base = base
        else:
            raise ConfigurationError(
                f"base must be one of {', '.join(POLICY_BASES)} or a callable obs -> action, "
                f"got {base!r}"
            )
        self._named = isinstance(base, str)
        self.action_space = spaces.Box(-1.0, 1.0, shape=self._low.shape, dtype=np.float32)
        self._obs: Any = None
        self._last: dict[str, Array] = {}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env and keep its observation for the base controller."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        return obs, info

    def action(self, action: Any) -> Array:
        """``u`` for the agent's ``a`` at the last observation."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self._low.shape:
            raise ValueError(f"expected an action of shape {self._low.shape}, got {a.shape}")
        base = np.asarray(self._base(self._obs), dtype=np.float64).reshape(self._low.shape)
        u = residual_action(base, a, self.residual_scale, self._low, self._high)
        self._last = {"base_action": base, "residual": a.copy(), "action": u}
        return u

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Send ``u`` on; report the composition in ``info["residual"]``."""
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        self._obs = obs
        info["residual"] = self._last
        if self.residual_penalty:
            a = self._last["residual"]
            reward = float(reward) - self.residual_penalty * float(a @ a)
        return obs, reward, terminated, truncated, info

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        if self._named:
            state["_base"] = None  # rebuilt from the unpickled env
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self._named:
            self._base = make_policy_base(self.env, self.base_name)
