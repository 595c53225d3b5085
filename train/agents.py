"""Trained agents read back from their run folders, and the zoo's agents deployed behind a shield.

A run folder is what ``python -m train`` writes (:mod:`train.run`): ``model.zip``,
``args.json`` (the algorithm, the env, the training shield, the seed, a residual
agent's base controller and scale) and, with ``normalize``, ``vecnormalize.pkl``.
:func:`load_agent` reads one (or a bare model ``.zip``) into a
:class:`TrainedAgent`; :meth:`TrainedAgent.act_on` gives the agent's
deterministic ``act(obs) -> action`` on an env (observations normalised as in
training; a residual agent acting through its base controller, as in training:
:class:`wrappers.residual.ResidualPolicy`). :func:`zoo_policy` deploys an agent
shipped with the package (:mod:`wrappers.zoo`) behind a shield.

Every problem with a folder (missing, a corrupt model, an unknown algorithm or
base controller, an agent trained on another env or observation shape) raises
:class:`~safe_envs.errors.ConfigurationError` naming it.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from safe_envs.errors import ConfigurationError
from train.algos import ALGOS, algo_class
from wrappers.policy import SafePolicy
from wrappers.residual import MAX_RESIDUAL_SCALE, POLICY_BASES, ResidualPolicy, make_policy_base
from wrappers.zoo import ZOO_DIR, zoo_folders

__all__ = ["TrainedAgent", "load_agent", "zoo_policy"]

Act = Callable[[np.ndarray], np.ndarray]


@dataclass
class TrainedAgent:
    """An SB3 model read from a run folder, with what its ``args.json`` says about it.

    Attributes:
        model: the SB3 model (loaded on the CPU).
        vecnorm: the ``VecNormalize`` statistics (``None`` without normalisation).
        algo: its algorithm (one of :data:`train.algos.ALGOS`).
        folder: the run folder (a bare model file's folder).
        env_id: the env it was trained on (``None``: not recorded).
        shield: the shield it trained behind (``None``: not recorded).
        seed: its training seed (``None``: not recorded).
        policy_base: the base controller of a residual agent (``"none"``: not residual).
        residual_scale: a residual agent's scale (``None`` without a base).
    """

    model: Any
    vecnorm: Any
    algo: str
    folder: Path
    env_id: str | None = None
    shield: str | None = None
    seed: int | None = None
    policy_base: str = "none"
    residual_scale: float | None = None

    @property
    def in_zoo(self) -> bool:
        """Whether the folder is one of the zoo's (shipped with the package)."""
        return ZOO_DIR in self.folder.resolve().parents

    def check_env(self, env_id: str, env: gym.Env) -> None:
        """Refuse an env the agent was not trained for (id or observation shape)."""
        if self.env_id is not None and self.env_id != env_id:
            raise ConfigurationError(
                f"the model in {self.folder} was trained on {self.env_id}, not {env_id}; "
                f"evaluate it with --env {self.env_id}"
            )
        want = self.model.observation_space.shape
        got = env.observation_space.shape
        if want != got:
            raise ConfigurationError(
                f"the model in {self.folder} expects observations of shape {want}, but {env_id} "
                f"with these env kwargs gives {got} (was it trained with other --env-kwargs?)"
            )

    def act_on(self, env: gym.Env) -> Act:
        """The deterministic ``act(obs) -> action`` on ``env`` (rebind for a new env)."""
        model, vecnorm = self.model, self.vecnorm

        def act_trained(obs: np.ndarray) -> np.ndarray:
            net_obs = vecnorm.normalize_obs(obs) if vecnorm is not None else obs
            return model.predict(net_obs, deterministic=True)[0]

        if self.policy_base == "none":
            return act_trained
        assert self.residual_scale is not None  # load_agent sets both
        base = make_policy_base(env, self.policy_base)
        return ResidualPolicy(act_trained, base, self.residual_scale, env.action_space)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigurationError(f"cannot read {path}: {exc}") from None


def _load_model(model_path: Path, algo: str | None) -> tuple[Any, str]:
    if not zipfile.is_zipfile(model_path):
        raise ConfigurationError(f"{model_path} is not an SB3 model (not a zip archive)")
    order = [algo] if algo else list(ALGOS)
    errors = []
    for name in order:
        try:
            return algo_class(name).load(model_path, device="cpu"), name
        except Exception as exc:  # noqa: BLE001 -- SB3 raises many types for a bad archive
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    raise ConfigurationError(
        f"cannot load the model {model_path} ({'; '.join(errors)[:300]}); is the file complete?"
    )


def _load_vecnormalize(path: Path) -> Any:
    try:
        with open(path, "rb") as f:
            vecnorm = pickle.load(f)  # our own run folder, trusted
    except Exception as exc:  # noqa: BLE001
        raise ConfigurationError(
            f"cannot read the normalisation statistics {path}: {exc}"
        ) from None
    if not hasattr(vecnorm, "normalize_obs"):
        raise ConfigurationError(f"{path} does not hold VecNormalize statistics")
    vecnorm.training = False
    return vecnorm


def _residual_args(args: dict[str, Any], folder: Path) -> tuple[str, float | None]:
    """``args.json``'s base controller and residual scale (a folder without them: no base)."""
    base = args.get("policy_base") or "none"
    if base == "none":
        return "none", None
    if base not in POLICY_BASES:
        raise ConfigurationError(
            f"{folder / 'args.json'} names an unknown policy_base {base!r} "
            f"(allowed: none, {', '.join(POLICY_BASES)})"
        )
    scale = args.get("residual_scale")
    if (
        isinstance(scale, bool)
        or not isinstance(scale, int | float)
        or not 0 < scale <= MAX_RESIDUAL_SCALE
    ):
        raise ConfigurationError(
            f"{folder / 'args.json'}: policy_base {base!r} needs a residual_scale in "
            f"(0, {MAX_RESIDUAL_SCALE}], got {scale!r}"
        )
    return base, float(scale)


def load_agent(path: str | Path) -> TrainedAgent:
    """The agent of a run folder (or of a model ``.zip``, with its folder's ``args.json``)."""
    path = Path(path)
    if not path.exists():
        raise ConfigurationError(f"no run folder or model file {str(path)!r}")
    folder = path if path.is_dir() else path.parent
    model_path = path / "model.zip" if path.is_dir() else path
    if not model_path.exists():
        raise ConfigurationError(
            f"{folder} is not a finished run folder: it has no model.zip (did the run complete?)"
        )
    args = _read_json(folder / "args.json") if (folder / "args.json").exists() else {}
    algo = args.get("algo")
    if algo is not None and algo not in ALGOS:
        raise ConfigurationError(f"{folder / 'args.json'} names an unknown algo {algo!r}")
    model, algo = _load_model(model_path, algo)
    vecnorm_path = folder / "vecnormalize.pkl"
    vecnorm = _load_vecnormalize(vecnorm_path) if vecnorm_path.exists() else None
    policy_base, residual_scale = _residual_args(args, folder)
    return TrainedAgent(
        model=model,
        vecnorm=vecnorm,
        algo=algo,
        folder=folder,
        env_id=args.get("env"),
        shield=args.get("shield"),
        seed=args.get("seed"),
        policy_base=policy_base,
        residual_scale=residual_scale,
    )


def zoo_policy(
    name: str, env: gym.Env, shield: str | Any | None = None, **filter_options: Any
) -> SafePolicy:
    """A shipped agent of the zoo, deployed behind a shield on ``env``.

    Args:
        name: ``ALGO/ENV/SHIELD`` (its first seed) or ``ALGO/ENV/SHIELD/seedK``
            (:mod:`wrappers.zoo`; e.g. ``"sac/ArmReach-v0/cbf"``), optionally ``zoo:``-prefixed.
        env: the env to act on (its id must be the agent's; it may be wrapped).
        shield: the shield (default: the one the agent trained behind, ``cbf`` for an
            agent trained unshielded).
        **filter_options: passed to the shield.

    The agent is read as ``python -m eval`` reads it (:func:`load_agent`), checked
    against ``env`` (its id and observation shape) and acts deterministically, as the
    zoo's evaluation did; a residual agent acts through its base controller on ``env``.

    Example:
        >>> import gymnasium as gym, safe_envs
        >>> from train.agents import zoo_policy
        >>> env = gym.make("safe_envs/AdaptiveCruise-v0")
        >>> pi = zoo_policy("sac/AdaptiveCruise-v0/cbf", env)
        >>> obs, _ = env.reset(seed=0)
        >>> env.action_space.contains(pi(obs).astype(env.action_space.dtype))
        True
    """
    from safe_envs.interface import check_env
    from wrappers.registry import check_shield

    folder = zoo_folders(name)[0]  # the name, the env and the shield checked before any load
    check_env("zoo_policy", env)
    if shield is not None:
        check_shield(shield, filter_options, owner="zoo_policy")
    agent = load_agent(folder)
    env_id = env.spec.id if env.spec is not None else agent.env_id
    agent.check_env(env_id or "", env)
    if shield is None:
        trained = agent.shield or "none"
        shield = trained if trained != "none" else "cbf"
    return SafePolicy.for_env(agent.act_on(env), env, shield=shield, **filter_options)
