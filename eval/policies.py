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
import json
import pickle
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from safe_envs.errors import ConfigurationError

__all__ = ["BUILTIN_POLICIES", "ZOO_PREFIX", "PolicySource", "expand_policy", "resolve_policy"]

#: the prefix of a zoo agent's name on the command line (``zoo:sac/ArmReach-v0/cbf``)
ZOO_PREFIX = "zoo:"

BUILTIN_POLICIES = ("random", "zero", "nominal", "clf_cbf")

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
    _model: Any = field(default=None, repr=False)
    _vecnorm: Any = field(default=None, repr=False)

    @property
    def trained(self) -> bool:
        """Whether this is an SB3 agent rather than a built-in."""
        return self._model is not None

    def check_env(self, env_id: str, env: gym.Env) -> None:
        """Refuse an env the agent was not trained for (id or observation shape)."""
        if not self.trained:
            return
        if self.env_id is not None and self.env_id != env_id:
            raise ConfigurationError(
                f"the model in {self.path} was trained on {self.env_id}, not {env_id}; "
                f"evaluate it with --env {self.env_id}"
            )
        want = self._model.observation_space.shape
        got = env.observation_space.shape
        if want != got:
            raise ConfigurationError(
                f"the model in {self.path} expects observations of shape {want}, but {env_id} "
                f"with these env kwargs gives {got} (was it trained with other --env-kwargs?)"
            )

    def bind(self, env: gym.Env) -> Act:
        """``act(obs) -> action`` for this env (rebind after constructing a new env)."""
        if self.trained:
            model, vecnorm = self._model, self._vecnorm

            def act_trained(obs: np.ndarray) -> np.ndarray:
                net_obs = vecnorm.normalize_obs(obs) if vecnorm is not None else obs
                return model.predict(net_obs, deterministic=True)[0]

            if self.policy_base == "none":
                return act_trained
            from wrappers.residual import ResidualPolicy, make_policy_base

            assert self.residual_scale is not None  # resolve_policy sets both
            base = make_policy_base(env, self.policy_base)
            return ResidualPolicy(act_trained, base, self.residual_scale, env.action_space)
        if self.name == "random":
            return lambda obs: env.action_space.sample()
        if self.name == "zero":
            zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
            return lambda obs: zero
        from wrappers.residual import make_policy_base

        # clf_cbf: the CLF-CBF QP centred at the nominal action, at the true state
        return make_policy_base(env, self.name)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigurationError(f"cannot read {path}: {exc}") from None


def _load_model(model_path: Path, algo: str | None) -> tuple[Any, str]:
    from train.run import ALGOS, algo_class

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
            vecnorm = pickle.load(f)  # noqa: S301 -- our own run folder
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
    from wrappers.residual import MAX_RESIDUAL_SCALE, POLICY_BASES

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
    folder = path if path.is_dir() else path.parent
    model_path = path / "model.zip" if path.is_dir() else path
    if not model_path.exists():
        raise ConfigurationError(
            f"{folder} is not a finished run folder: it has no model.zip (did the run complete?)"
        )
    args = _read_json(folder / "args.json") if (folder / "args.json").exists() else {}
    algo = args.get("algo")
    from train.run import ALGOS

    if algo is not None and algo not in ALGOS:
        raise ConfigurationError(f"{folder / 'args.json'} names an unknown algo {algo!r}")
    model, algo = _load_model(model_path, algo)
    vecnorm_path = folder / "vecnormalize.pkl"
    vecnorm = _load_vecnormalize(vecnorm_path) if vecnorm_path.exists() else None
    shield = args.get("shield")
    trained = f"trained with {shield}" if shield and shield != "none" else "trained unshielded"
    policy_base, residual_scale = _residual_args(args, folder)
    if policy_base != "none":
        trained += f", residual on {policy_base}"
    from wrappers.zoo import ZOO_DIR

    zoo = " zoo" if ZOO_DIR in folder.resolve().parents else ""
    return PolicySource(
        name=str(path),
        label=f"{algo.upper()}{zoo} ({trained})",
        env_id=args.get("env"),
        algo=algo,
        trained_shield=shield,
        seed=args.get("seed"),
        path=folder,
        policy_base=policy_base,
        residual_scale=residual_scale,
        _model=model,
        _vecnorm=vecnorm,
    )
