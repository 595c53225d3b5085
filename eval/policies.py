"""Policies the evaluator can run: built-ins by name, or trained SB3 agents from run folders.

A *policy source* is resolved once (:func:`resolve_policy`) and then bound to
each fresh env (:meth:`PolicySource.bind`), giving ``act(obs) -> action``:

- ``random``: uniform samples from the action space (seeded by the episode);
- ``zero``: the zero action;
- ``nominal``: the env's reference controller (:func:`safe_envs.nominal.nominal_policy`);
- ``clf_cbf``: the CLF-CBF QP of eq. 9.34 (:class:`wrappers.CLFCBFController`),
  centred at the nominal action and reading the true state;
- a run folder written by ``python -m train`` (``model.zip`` plus
  ``args.json``; ``vecnormalize.pkl`` is applied when present), or a model
  ``.zip`` file (its folder's ``args.json`` is used when present). An agent
  trained as a residual on a base controller (``args.json``'s ``policy_base``
  and ``residual_scale``) acts through the same composition
  (:class:`wrappers.residual.ResidualPolicy` on the env's base), so the
  evaluated agent is the trained one;
- ``zoo:ALGO/ENV/SHIELD[/seedK]``: an agent shipped with the package
  (:mod:`wrappers.zoo`), its run folder(s) read as above; without ``/seedK``
  every seed (:func:`expand_policy`), one configuration as a sweep's run folders.

Every problem with a source (a missing folder, a corrupt model, an agent
trained on another env or with another observation shape, an unknown name)
raises :class:`~safe_envs.errors.ConfigurationError` naming it.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from safe_envs.errors import ConfigurationError

__all__ = [
    "BUILTIN_POLICIES",
    "SHIELD_LABELS",
    "ZOO_PREFIX",
    "PolicySource",
    "configuration_label",
    "expand_policy",
    "resolve_policy",
]

#: the prefix of a zoo agent's name on the command line (``zoo:sac/ArmReach-v0/cbf``)
ZOO_PREFIX = "zoo:"

BUILTIN_POLICIES = ("random", "zero", "nominal", "clf_cbf")
#: how reports name a shield (other shields by their registered name)
SHIELD_LABELS = {"none": "no shield", "cbf": "CBF shield", "clf_cbf": "CLF-CBF shield"}

Act = Callable[[np.ndarray], np.ndarray]


@dataclass
class PolicySource:
    """A resolved policy: a built-in name or a trained agent, with what is known about it."""

    name: str
    label: str
    env_id: str | None = None  # the env a trained agent was trained on
    algo: str | None = None
    trained_shield: str | None = None
    seed: int | None = None
    path: Path | None = None
    policy_base: str = "none"  # the base controller a residual agent was trained on
    residual_scale: float | None = None
    agent: Any = field(default=None, repr=False)  # the train.agents.TrainedAgent

    @property
    def trained(self) -> bool:
        """Whether this is an SB3 agent rather than a built-in."""
        return self.agent is not None

    def check_env(self, env_id: str, env: gym.Env) -> None:
        """Refuse an env the agent was not trained for (id or observation shape)."""
        if self.trained:
            self.agent.check_env(env_id, env)

    def bind(self, env: gym.Env) -> Act:
        """``act(obs) -> action`` for this env (rebind after constructing a new env)."""
        if self.trained:
            return self.agent.act_on(env)
        if self.name == "random":
            return lambda obs: env.action_space.sample()
        if self.name == "zero":
            zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
            return lambda obs: zero
        from wrappers.residual import make_policy_base

        # clf_cbf: the CLF-CBF QP centred at the nominal action, at the true state
        return make_policy_base(env, self.name)


def expand_policy(spec: str) -> list[str]:
    """``spec`` as policy specs of one agent each: a zoo group -> its seeds' run folders."""
    if not spec.startswith(ZOO_PREFIX):
        return [spec]
    from wrappers.zoo import zoo_folders

    return [str(folder) for folder in zoo_folders(spec)]


def resolve_policy(spec: str) -> PolicySource:
    """A built-in name, a zoo agent or a run folder / model file -> :class:`PolicySource`."""
    if spec in BUILTIN_POLICIES:
        labels = {"clf_cbf": "CLF-CBF QP"}
        return PolicySource(name=spec, label=labels.get(spec, spec))
    if spec.startswith(ZOO_PREFIX):
        folders = expand_policy(spec)
        if len(folders) != 1:
            raise ConfigurationError(
                f"{spec!r} names {len(folders)} zoo agents (one per seed); name one with "
                f"/seedK, or use expand_policy"
            )
        spec = folders[0]
    path = Path(spec)
    if not path.exists():
        close = difflib.get_close_matches(spec, BUILTIN_POLICIES, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigurationError(
            f"policy {spec!r} is neither a built-in ({', '.join(BUILTIN_POLICIES)}) nor an "
            f"existing run folder or model file{hint}"
        )
    from train.agents import load_agent

    agent = load_agent(path)
    shield = agent.shield
    trained = f"trained with {shield}" if shield and shield != "none" else "trained unshielded"
    if agent.policy_base != "none":
        trained += f", residual on {agent.policy_base}"
    zoo = " zoo" if agent.in_zoo else ""
    return PolicySource(
        name=str(path),
        label=f"{agent.algo.upper()}{zoo} ({trained})",
        env_id=agent.env_id,
        algo=agent.algo,
        trained_shield=shield,
        seed=agent.seed,
        path=agent.folder,
        policy_base=agent.policy_base,
        residual_scale=agent.residual_scale,
        agent=agent,
    )


def configuration_label(source: PolicySource, shield: str) -> str:
    """A report's name for ``source`` behind ``shield`` (``"nominal + CBF shield"``)."""
    if source.name == "clf_cbf" and shield == "none":
        return source.label
    return f"{source.label} + {SHIELD_LABELS.get(shield, shield)}"
