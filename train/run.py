"""One training run: build the (shielded) envs, train an SB3 agent, write a self-describing folder.

Run folder ``<log_folder>/<algo>/<Env>_<shield>_seed<k>/`` (``<Env>_<shield>_<base>_seed<k>``
for a residual agent on a base controller, ``--policy-base``):

* ``model.zip`` and, with ``normalize``, ``vecnormalize.pkl``;
* ``config.yaml``: the resolved configuration (hyperparameters after the YAML
  defaults and command-line overrides, env and shield options);
* ``args.json`` and ``command.txt``: the arguments (with the resolved ``policy_base``,
  ``residual_scale``, ``residual_penalty``, ``residual_warmup`` and ``shaping_weight``;
  ``python -m eval`` reads the first two to rebuild the agent's base controller) and the
  exact command;
* ``episodes.csv``: one row per training episode (return, length, cost,
  violation steps, success, interventions, infeasible steps, fallbacks, mean
  correction; see :mod:`train.callbacks`);
* ``evaluations.csv``: periodic evaluations on separate envs, with and/or
  without the shield;
* ``lagrangian.csv`` (``ppo_lag``, ``sac_lag``): every update of the Lagrange
  multiplier (timestep, episodes, their mean cost, the cost limit, the multiplier;
  :mod:`train.lagrangian`);
* ``summary.json``: totals over training, throughput, the final evaluation;
* ``tensorboard/`` when TensorBoard is installed.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import shlex
import sys
import time
from collections.abc import Iterator
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import safe_envs
from safe_envs.errors import ConfigurationError, check_bool, check_choice, check_range
from safe_envs.interface import env_class
from train.algos import ALGOS, LAGRANGIAN, OFF_POLICY, algo_class
from train.callbacks import ResidualWarmup, SafetyLogger

__all__ = [
    "ALGOS",
    "FINAL_SEED",
    "RunConfig",
    "algo_class",
    "evaluate_policy",
    "final_line",
    "finished",
    "run_training",
    "train_many",
    "wrap_env",
]

#: ``--vec-env``: SB3's ``DummyVecEnv``/``SubprocVecEnv`` of single envs, or the env's native
#: vector env (all sub-environments at once, one batched shield call; :mod:`train.vec_env`)
VEC_ENVS = ("dummy", "subproc", "native")


@dataclass
class RunConfig:
    """Everything that defines a run (written to ``config.yaml``)."""

    algo: str = "sac"
    env: str = "safe_envs/AdaptiveCruise-v0"
    n_timesteps: int | None = None
    seed: int = 0
    n_envs: int | None = None
    vec_env: str = "dummy"
    shield: str = "none"
    shield_kwargs: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    hyperparams: dict[str, Any] = field(default_factory=dict)
    log_folder: str = "runs"
    eval_freq: int = 0
    eval_episodes: int = 5
    eval_both: bool = False
    progress: bool = False
    device: str = "cpu"
    command: str = ""
    #: the agent's base controller, residual scale and shaping weight (``None``: the YAML's,
    #: else :data:`train.config.LEARNING_DEFAULTS`; ``residual_penalty`` and
    #: ``residual_warmup`` come from the YAML or ``--hyperparams`` only)
    policy_base: str | None = None
    residual_scale: float | None = None
    shaping_weight: float | None = None
    #: a Lagrangian algorithm's cost limit ``d``, expected cost per episode (``None``: the YAML's)
    cost_limit: float | None = None

    def learning(self) -> dict[str, Any]:
        """Each key of ``LEARNING_DEFAULTS``: the flag, else the YAML, else the built-in default."""
        from train.config import LEARNING_DEFAULTS, load_hyperparams

        table = {**load_hyperparams(self.algo, self.env), **self.hyperparams}
        return {
            key: value
            if (value := getattr(self, key, None)) is not None
            else table.get(key, LEARNING_DEFAULTS[key])
            for key in LEARNING_DEFAULTS
        }

    def run_dir(self) -> Path:
        """Where this run writes."""
        name = self.env.split("/")[-1].split("-")[0]
        base = self.learning()["policy_base"] if self.algo in ALGOS else "none"
        tag = f"_{base}" if base != "none" else ""
        return Path(self.log_folder) / self.algo / f"{name}_{self.shield}{tag}_seed{self.seed}"


def _split_shield_kwargs(cfg: RunConfig) -> tuple[dict[str, Any], float, str]:
    """Shield options -> (filter options, correction penalty, replay-buffer action)."""
    opts = dict(cfg.shield_kwargs)
    penalty = check_range("correction_penalty", opts.pop("correction_penalty", 0.0), 0.0)
    buffer_action = opts.pop("buffer_action", "proposed")
    check_choice("buffer_action", buffer_action, ["proposed", "executed"])
    if buffer_action == "executed" and cfg.algo not in OFF_POLICY:
        raise ConfigurationError(
            f"buffer_action:executed needs an off-policy algorithm ({', '.join(OFF_POLICY)}); "
            f"{cfg.algo} learns from its own sampled actions and their log-probabilities"
        )
    return opts, penalty, buffer_action


def _check_learning(cfg: RunConfig, buffer_action: str) -> dict[str, Any]:
    """The resolved ``LEARNING_DEFAULTS`` keys (base, residual, shaping), checked."""
    from wrappers.residual import MAX_RESIDUAL_SCALE, POLICY_BASES

    opts = cfg.learning()
    base = check_choice("policy_base", opts["policy_base"], ["none", *POLICY_BASES])
    check_range("residual_scale", opts["residual_scale"], 0.0, MAX_RESIDUAL_SCALE,
                low_inclusive=False)  # fmt: skip
    check_range("shaping_weight", opts["shaping_weight"], 0.0)
    check_range("residual_penalty", opts["residual_penalty"], 0.0)
    warmup = opts["residual_warmup"]
    if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 0:
        raise ConfigurationError(f"residual_warmup={warmup!r} must be a whole number of steps >= 0")
    if base == "none" and cfg.residual_scale is not None:
        raise ConfigurationError("--residual-scale given but --policy-base none (no residual)")
    if cfg.vec_env == "native" and (base != "none" or opts["shaping_weight"] > 0):
        raise ConfigurationError(
            "--vec-env native steps the plant without single-env wrappers: a residual "
            "policy (--policy-base) or shaping (--shaping-weight) needs --vec-env dummy or subproc"
        )
    if base != "none" and buffer_action == "executed":
        raise ConfigurationError(
            "buffer_action:executed stores the shield's action in the plant's units, but a "
            f"residual agent (--policy-base {base}) acts in residual units; use "
            "buffer_action:proposed"
        )
    return opts


def start_residual_at_zero(model: Any) -> Any:
    """Zero the actor's mean output layer, so a residual agent starts as its base (``a = 0``).

    As in residual policy learning (Silver et al. 2018, "Residual Policy
    Learning", where the residual's last layer starts at zero): the first
    policy is the base controller behind the shield, not a random correction of
    it. SAC's ``actor.mu``, TD3's and DDPG's last linear layer of ``actor.mu``
    (their targets synced) and PPO's and A2C's ``action_net``; the other layers
    keep their initialisation, so the gradient moves the output at once. Returns
    the zeroed layer (what :class:`train.callbacks.ResidualWarmup` holds still).
    """
    import torch

    policy = model.policy
    actor = getattr(policy, "actor", None)
    if actor is not None:
        layers = [m for m in actor.mu.modules() if isinstance(m, torch.nn.Linear)]
    else:
        layers = [policy.action_net]
    with torch.no_grad():
        layers[-1].weight.zero_()
        layers[-1].bias.zero_()
    if getattr(policy, "actor_target", None) is not None:
        policy.actor_target.load_state_dict(actor.state_dict())
    return layers[-1]


@contextlib.contextmanager
def _flag(flag: str) -> Iterator[None]:
    """Re-raise a :class:`ConfigurationError` as the same error prefixed with ``flag``."""
    try:
        yield
    except ConfigurationError as exc:
        raise type(exc)(f"{flag}: {exc}") from None


def _check_env_and_shield_kwargs(cfg: RunConfig) -> str:
    """``--env-kwargs`` (names, then values: the env is built once) and ``--shield-kwargs``.

    Returns:
        the replay buffer's action (``buffer_action`` of the shield's options).
    """
    from train.config import check_keys, signature_keys

    env_cls: Any = env_class(cfg.env)
    with _flag("--env-kwargs"):
        names = signature_keys(env_cls.__init__) - {"render_mode"}
        check_keys(cfg.env_kwargs, names, f"{cfg.env.split('/')[-1]} argument")
        gym.make(cfg.env, **cfg.env_kwargs).close()  # the values: the env's constructor checks
    if cfg.shield == "none" and cfg.shield_kwargs:
        raise ConfigurationError("--shield-kwargs given but --shield none")
    if cfg.shield == "none":
        return "proposed"
    from wrappers.registry import check_shield, shield_options

    with _flag("--shield-kwargs"):
        shield_keys = shield_options(cfg.shield) | {"correction_penalty", "buffer_action"}
        check_keys(cfg.shield_kwargs, shield_keys, f"{cfg.shield} shield option")
        filter_opts, _, buffer_action = _split_shield_kwargs(cfg)
        check_shield(cfg.shield, filter_opts, owner="")
    return buffer_action


#: hyperparameters that must be positive, and those that are fractions in [0, 1]
_POSITIVE = ("learning_rate", "batch_size", "buffer_size", "n_steps", "n_epochs")
_FRACTIONS = ("gamma", "gae_lambda", "tau")


def _check_hyperparam_values(cfg: RunConfig, classes: list[type]) -> None:
    """``--hyperparams`` values of the default's kind (a number for a number), and in range.

    The default is the YAML's, else the SB3 constructor's: where it is a number the
    value must be one (or a list, as SB3's ``train_freq: [1, episode]``), where it is a
    bool a bool; a value whose default is ``None`` or text (``ent_coef: auto`` or a number)
    is left to SB3.
    """
    defaults: dict[str, Any] = {}
    for c in reversed(classes):  # a subclass's default wins
        for name, param in inspect.signature(c.__init__).parameters.items():
            if param.default is not param.empty:
                defaults[name] = param.default
    from train.config import load_hyperparams

    defaults.update(load_hyperparams(cfg.algo, cfg.env))
    for key, value in cfg.hyperparams.items():
        default = defaults.get(key)
        if isinstance(default, bool):
            check_bool(key, value)
        elif isinstance(default, int | float) and (
            isinstance(value, bool) or not isinstance(value, int | float | list | tuple)
        ):  # (a list: SB3's pairs, train_freq:[1, episode])
            raise ConfigurationError(
                f"{key}={value!r} must be a number (the default is {default!r})"
            )
        if (
            isinstance(default, int)
            and not isinstance(default, bool)
            and isinstance(value, float)
            and not value.is_integer()
        ):  # (SB3 takes batch_size, n_steps, ... as whole numbers)
            raise ConfigurationError(
                f"{key}={value!r} must be a whole number (the default is {default!r})"
            )
        if key in _POSITIVE:
            check_range(key, value, 0.0, low_inclusive=False)
        elif key in _FRACTIONS:
            check_range(key, value, 0.0, 1.0)


def _check_budget(cfg: RunConfig, params: dict[str, Any]) -> None:
    """``n_timesteps`` and ``n_envs`` (the flag's, else the YAML's): whole numbers >= 1.

    The error names the value and where it came from; ``params`` gets the integers.
    """
    for key, flag in (("n_timesteps", "-n/--n-timesteps"), ("n_envs", "--n-envs")):
        given = getattr(cfg, key)
        value = params[key] if given is None else given
        if isinstance(value, float) and value.is_integer():
            value = int(value)  # (a YAML 1e5 written 100000.0)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            where = flag if given is not None else f"the {cfg.algo} YAML's {key}"
            raise ConfigurationError(f"{key}={value!r} (from {where}) must be an integer >= 1")
        params[key] = value


def validate(cfg: RunConfig) -> dict[str, Any]:
    """Check every name and key; return the resolved hyperparameters."""
    from stable_baselines3.common.base_class import BaseAlgorithm

    from train.config import RUN_KEYS, check_keys, load_hyperparams, signature_keys
    from wrappers.registry import shield_names

    check_choice("algo", cfg.algo, ALGOS)
    check_choice("env", cfg.env, sorted(safe_envs.ENV_IDS))
    check_choice("vec_env", cfg.vec_env, list(VEC_ENVS))
    if cfg.vec_env == "native" and gym.spec(cfg.env).vector_entry_point is None:
        from train.vec_env import native_env_ids

        raise ConfigurationError(
            f"--vec-env native: {cfg.env} has no native vector env (envs with one: "
            f"{', '.join(native_env_ids(sorted(safe_envs.ENV_IDS)))}); use dummy or subproc"
        )
    check_choice("shield", cfg.shield, ["none", *shield_names()])
    buffer_action = _check_env_and_shield_kwargs(cfg)
    params = load_hyperparams(cfg.algo, cfg.env)
    params.update(cfg.hyperparams)
    if cfg.cost_limit is not None:
        if cfg.algo not in LAGRANGIAN:
            raise ConfigurationError(
                f"--cost-limit {cfg.cost_limit} needs a Lagrangian algorithm "
                f"(--algo {' or '.join(LAGRANGIAN)}); {cfg.algo} does not constrain the cost"
            )
        params["cost_limit"] = cfg.cost_limit
    for key in ("cost_limit", "lagrangian_multiplier_init", "lambda_lr"):
        if key in params:  # cost_limit: expected cost per episode
            check_range(key, params[key], 0.0)
    # the constructor arguments of the class and of every SB3 class it extends
    classes = [c for c in algo_class(cfg.algo).__mro__ if issubclass(c, BaseAlgorithm)]
    algo_keys = signature_keys(*(c.__init__ for c in classes))
    with _flag("--hyperparams"):
        check_keys(
            params,
            (algo_keys | RUN_KEYS) - {"env", "seed", "device", "tensorboard_log"},
            f"{cfg.algo} hyperparameter",
        )
        _check_hyperparam_values(cfg, classes)
    params.update(_check_learning(cfg, buffer_action))
    _check_budget(cfg, params)
    return params


def wrap_env(
    env: gym.Env,
    shield: str = "none",
    shield_options: dict[str, Any] | None = None,
    correction_penalty: float = 0.0,
    policy_base: str = "none",
    residual_scale: float = 0.5,
    shaping_weight: float = 0.0,
    gamma: float = 0.99,
    residual_penalty: float = 0.0,
) -> gym.Env:
    """The training wrappers, innermost first: the shield, the residual policy, the shaping.

    The shield sits next to the plant, so it filters the residual agent's composed
    action and the plant receives only the shield's action; the shaping only reads
    the state and can go anywhere (outermost: ``Monitor``, below all of them, logs
    the env's own return).
    """
    from wrappers import CBFSafetyWrapper
    from wrappers.residual import ResidualPolicyWrapper
    from wrappers.shaping import PotentialShapingWrapper

    if shield != "none":
        env = CBFSafetyWrapper(
            env, shield, correction_penalty=correction_penalty, **(shield_options or {})
        )
    if policy_base != "none":
        env = ResidualPolicyWrapper(env, policy_base, residual_scale, residual_penalty)
    if shaping_weight > 0:
        env = PotentialShapingWrapper(env, gamma, shaping_weight)
    return env


def _make_env(cfg: RunConfig, shielded: bool, penalty: float = 0.0) -> gym.Env:
    """An evaluation env: the shield (if ``shielded``) and the agent's base, no shaping."""
    learning = cfg.learning()
    opts = _split_shield_kwargs(cfg)[0] if cfg.shield != "none" else {}
    return wrap_env(
        gym.make(cfg.env, **cfg.env_kwargs),
        cfg.shield if shielded else "none",
        opts,
        penalty,
        learning["policy_base"],
        learning["residual_scale"],
    )


def evaluate_policy(model: Any, cfg: RunConfig, shielded: bool, episodes: int, seed: int):
    """Deterministic episodes on a fresh env; one row per episode (raw env reward)."""
    env = _make_env(cfg, shielded)
    vecnorm = model.get_vec_normalize_env()
    rows = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        ret, cost, length, interventions, info = 0.0, 0.0, 0, 0, {}
        while True:
            net_obs = vecnorm.normalize_obs(obs) if vecnorm is not None else obs
            action, _ = model.predict(net_obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            ret += float(reward)
            cost += float(info["cost"])
            length += 1
            interventions += int(info.get("shield", {}).get("intervened", False))
            if terminated or truncated:
                break
        rows.append(
            {
                "shielded": int(shielded),
                "episode": k,
                "return": ret,
                "length": length,
                "violation_steps": int(cost),
                "success": int(bool(info["is_success"])),
                "interventions": interventions,
            }
        )
    env.close()
    return rows


def finished(cfg: RunConfig) -> bool:
    """Whether ``cfg.run_dir()`` is a finished run trained with exactly this configuration.

    Finished: ``summary.json`` (written last) exists, and ``args.json`` holds the same
    arguments, the command, the progress display and the log folder aside (hyperparameter
    overrides compared by what they resolve to), with what the run resolved
    from the YAML (:meth:`RunConfig.learning`: the base controller, residual scale and
    penalty, shaping weight) compared by value. ``python -m train.sweep`` and
    ``python -m eval.demo`` reuse such a run instead of training it again.
    """
    folder = cfg.run_dir()
    if not (folder / "summary.json").exists() or not (folder / "args.json").exists():
        return False
    ignore = {"command", "progress", "log_folder"}  # (a run folder moved is the same run)
    try:
        recorded = json.loads((folder / "args.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    old = {k: v for k, v in recorded.items() if k not in ignore}
    expected = asdict(cfg)
    resolve = getattr(cfg, "learning", None)
    if callable(resolve):
        expected.update(resolve())
    # an override equal to the YAML's own value changes nothing: compare what the runs
    # trained with (a run trained with --hyperparams policy_base:clf_cbf is the default run
    # once the YAML says clf_cbf, and the other way round)
    yaml_params = _yaml_params(cfg)
    for args in (old, expected):
        if isinstance(args.get("hyperparams"), dict):
            args["hyperparams"] = {
                k: v for k, v in args["hyperparams"].items() if k not in yaml_params
                or yaml_params[k] != v
            }  # fmt: skip
    # a field added to RunConfig after the run was written matches at its default value
    for f in fields(cfg):
        if f.name not in recorded and f.name in expected:
            default = f.default if f.default is not MISSING else f.default_factory()  # type: ignore[misc]
            if expected[f.name] == default:
                del expected[f.name]
    return old == {k: v for k, v in expected.items() if k not in ignore}


def _yaml_params(cfg: Any) -> dict[str, Any]:
    """The YAML hyperparameters of ``cfg``'s algorithm and env (``{}`` if it has none)."""
    from train.config import load_hyperparams

    algo, env = getattr(cfg, "algo", None), getattr(cfg, "env", None)
    if algo not in ALGOS or not isinstance(env, str):
        return {}
    return load_hyperparams(algo, env)


@dataclass(frozen=True)
class _Resolved:
    """A run's resolved hyperparameters (:func:`validate`'s), split by who takes them."""

    n_timesteps: int
    n_envs: int
    normalize: bool
    policy: str
    #: the ``LEARNING_DEFAULTS`` keys: base controller, residual, shaping (the wrappers')
    learning: dict[str, Any]
    #: the rest: the SB3 algorithm's keyword arguments
    algo: dict[str, Any]

    @classmethod
    def split(cls, params: dict[str, Any], buffer_action: str) -> _Resolved:
        """Take the run's own keys and the learning keys out of ``params``.

        ``buffer_action="executed"`` adds the replay buffer that stores the shield's
        action (:class:`train.buffers.ExecutedActionReplayBuffer`) to the algorithm's
        arguments.
        """
        from train.buffers import ExecutedActionReplayBuffer
        from train.config import LEARNING_DEFAULTS

        n_timesteps = int(params.pop("n_timesteps"))
        n_envs = int(params.pop("n_envs"))
        normalize = bool(params.pop("normalize", False))
        policy = params.pop("policy", "MlpPolicy")
        learning = {key: params.pop(key) for key in LEARNING_DEFAULTS}
        if buffer_action == "executed":
            params["replay_buffer_class"] = ExecutedActionReplayBuffer
        return cls(n_timesteps, n_envs, normalize, policy, learning, dict(params))

    def record(self) -> dict[str, Any]:
        """Everything resolved, in the order of ``config.yaml``'s ``resolved_hyperparams``."""
        return {
            "n_timesteps": self.n_timesteps,
            "n_envs": self.n_envs,
            "normalize": self.normalize,
            "policy": self.policy,
            **self.learning,
            **self.algo,
        }


def run_training(cfg: RunConfig, status_every: float = 0.0) -> dict[str, Any]:
    """Train one agent; return the summary (also written to ``summary.json``).

    ``status_every > 0``: print a status line (run, steps, return, violations) at least
    every ``status_every`` seconds while training (:class:`train.callbacks.SafetyLogger`).
    """
    params = validate(cfg)
    if cfg.device == "cpu":
        import torch

        torch.set_num_threads(1)  # small MLPs: one thread is fastest, and seeds run side by side
    out = cfg.run_dir()
    out.mkdir(parents=True, exist_ok=True)
    shielded = cfg.shield != "none"
    filter_opts, penalty, buffer_action = _split_shield_kwargs(cfg) if shielded else ({}, 0.0, "")
    run = _Resolved.split(params, buffer_action)
    venv = _make_vec_env(cfg, run, filter_opts, penalty)
    model, callbacks = _make_model(cfg, run, venv, out)

    def evaluate(m: Any) -> list[dict[str, Any]]:
        modes = [False, True] if cfg.eval_both and shielded else [shielded]
        episodes = cfg.eval_episodes
        return [row for s in modes for row in evaluate_policy(m, cfg, s, episodes, FINAL_SEED)]

    logger = SafetyLogger(
        out,
        evaluate if cfg.eval_freq > 0 else None,
        cfg.eval_freq,
        status_every=status_every,
        name=f"{cfg.algo}/{out.name}",
        total_steps=run.n_timesteps,
    )
    if cfg.algo in LAGRANGIAN:
        from train.lagrangian import LagrangeLog

        callbacks.append(LagrangeLog(out))
    _write_arguments(cfg, run, buffer_action, out)
    wall = _learn(model, logger, callbacks, run.n_timesteps, cfg.progress)
    model.save(out / "model.zip")
    if run.normalize:
        venv.save(str(out / "vecnormalize.pkl"))
    if status_every > 0:
        logger.status(f"evaluating {cfg.eval_episodes} episodes")
    final = evaluate(model)
    venv.close()
    summary = _summary(cfg, model, run.n_timesteps, wall, logger.totals, final)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if status_every > 0:
        logger.status(f"done: {final_line(summary['final_evaluation'])}, {wall:.0f} s training")
    return summary


def _make_vec_env(
    cfg: RunConfig, run: _Resolved, filter_opts: dict[str, Any], penalty: float
) -> Any:
    """The training envs: native, or SB3's vector env of wrapped single envs; then normalised."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    if cfg.vec_env == "native":
        from train.vec_env import make_native_vec_env

        venv = make_native_vec_env(
            cfg.env, run.n_envs, cfg.seed, cfg.env_kwargs, cfg.shield, filter_opts, penalty
        )
    else:
        venv = make_vec_env(
            cfg.env,
            n_envs=run.n_envs,
            seed=cfg.seed,
            env_kwargs=cfg.env_kwargs,
            vec_env_cls=SubprocVecEnv if cfg.vec_env == "subproc" else DummyVecEnv,
            wrapper_class=wrap_env,
            wrapper_kwargs={
                "shield": cfg.shield,
                "shield_options": filter_opts,
                "correction_penalty": penalty,
                "gamma": run.algo.get("gamma", 0.99),
                **{k: v for k, v in run.learning.items() if k != "residual_warmup"},
            },
        )
    if run.normalize:
        venv = VecNormalize(venv, gamma=run.algo.get("gamma", 0.99))
    return venv


def _make_model(cfg: RunConfig, run: _Resolved, venv: Any, out: Path) -> tuple[Any, list[Any]]:
    """The SB3 agent (TensorBoard logs under ``out`` when installed) and its own callbacks.

    A residual agent starts at its base controller (:func:`start_residual_at_zero`), its
    output layer held still for ``residual_warmup`` steps (:class:`ResidualWarmup`).
    """
    tensorboard = None
    try:
        import tensorboard as _tb  # noqa: F401

        tensorboard = str(out / "tensorboard")
    except ImportError:
        pass
    model = algo_class(cfg.algo)(
        run.policy, venv, seed=cfg.seed, device=cfg.device, tensorboard_log=tensorboard, **run.algo
    )
    callbacks: list[Any] = []
    if run.learning["policy_base"] != "none":
        output = start_residual_at_zero(model)
        if run.learning["residual_warmup"] > 0:
            callbacks.append(ResidualWarmup(output, run.learning["residual_warmup"]))
    return model, callbacks


def _write_arguments(cfg: RunConfig, run: _Resolved, buffer_action: str, out: Path) -> None:
    """``config.yaml`` (the resolved configuration), ``args.json`` and ``command.txt``."""
    resolved = run.record()
    if buffer_action == "executed":
        resolved["replay_buffer_class"] = "ExecutedActionReplayBuffer"
    config = {**asdict(cfg), "resolved_hyperparams": resolved}
    (out / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    (out / "args.json").write_text(json.dumps({**asdict(cfg), **run.learning}, indent=2))
    (out / "command.txt").write_text((cfg.command or shlex.join(sys.argv)) + "\n")


def _learn(
    model: Any, logger: Any, callbacks: list[Any], n_timesteps: int, progress: bool
) -> float:
    """Train ``model`` for ``n_timesteps``, the logger first among the callbacks; the seconds."""
    from stable_baselines3.common.callbacks import CallbackList

    callback = CallbackList([logger, *callbacks]) if callbacks else logger
    start = time.perf_counter()
    model.learn(total_timesteps=n_timesteps, callback=callback, progress_bar=progress)
    return time.perf_counter() - start


def _summary(
    cfg: RunConfig,
    model: Any,
    n_timesteps: int,
    wall: float,
    training: dict[str, Any],
    final: list[dict[str, Any]],
) -> dict[str, Any]:
    """``summary.json``: the run, its throughput, its training totals and final evaluation."""
    summary = {
        "algo": cfg.algo,
        "env": cfg.env,
        "shield": cfg.shield,
        "seed": cfg.seed,
        "n_timesteps": n_timesteps,
        "wall_time_s": wall,
        "steps_per_s": n_timesteps / wall,
        "training": training,
        "final_evaluation": _aggregate(final),
    }
    if cfg.algo in LAGRANGIAN:
        summary["cost_limit"] = float(model.cost_limit)
        summary["lagrange_multiplier"] = float(model.lagrange_multiplier)
    return summary


def final_line(final: dict[str, Any]) -> str:
    """A run's own final evaluation (``summary.json``'s ``final_evaluation``), labelled.

    ``"final evaluation (5 episodes, reset seeds 10000-10004): shielded return 270.1, ..."``:
    the episodes reset with :data:`FINAL_SEED` ``+ k``, the same for every training seed
    (not the seeds of ``python -m eval`` or ``python -m train.sweep``'s table).
    """
    n = max((e["episodes"] for e in final.values()), default=0)
    seeds = f"{FINAL_SEED}-{FINAL_SEED + n - 1}" if n > 1 else str(FINAL_SEED)
    count = f"{n} episode{'s' if n != 1 else ''}, reset seed{'s' if n > 1 else ''} {seeds}"
    return f"final evaluation ({count}): " + "; ".join(
        f"{mode} return {e['mean_return']:.1f}, success {e['success_rate']:.0%}, "
        f"{e['violation_steps']} violation steps"
        for mode, e in final.items()
    )


def _aggregate(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for shielded in sorted({r["shielded"] for r in rows}):
        sel = [r for r in rows if r["shielded"] == shielded]
        out["shielded" if shielded else "unshielded"] = {
            "episodes": len(sel),
            "mean_return": float(np.mean([r["return"] for r in sel])),
            "success_rate": float(np.mean([r["success"] for r in sel])),
            "violation_steps": int(sum(r["violation_steps"] for r in sel)),
            "episodes_with_violation": int(sum(r["violation_steps"] > 0 for r in sel)),
        }
    return out


#: the reset seed of a run's first final-evaluation episode (episode k: ``FINAL_SEED + k``)
FINAL_SEED = 10_000

#: seconds between the status lines of runs in worker processes (:func:`train_many`)
STATUS_EVERY_S = 10.0


def train_many(
    configs: list[RunConfig], workers: int | None = None, status_every: float | None = None
) -> list[dict[str, Any]]:
    """Run :func:`run_training` for every config: in this process for one, else in parallel.

    Several configs run in ``spawn``-ed processes (forking a process whose torch
    thread pools are running deadlocks), ``workers`` at a time (default: the
    CPU count), without progress bars but with a status line per run at least
    every ``status_every`` seconds (default :data:`STATUS_EVERY_S`; ``0``: silent);
    the summaries come back in order. One config trains in this process, with its
    progress bar (``cfg.progress``) and status lines only if ``status_every`` is given.
    """
    if not configs:
        return []
    if len(configs) == 1:
        return [run_training(configs[0], status_every or 0.0)]
    import functools
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor
    from dataclasses import replace

    quiet = [replace(cfg, progress=False) for cfg in configs]
    workers = workers or min(len(quiet), os.cpu_count() or 1)
    every = STATUS_EVERY_S if status_every is None else status_every
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=spawn, initializer=_exit_with_parent
    ) as pool:
        return list(pool.map(functools.partial(run_training, status_every=every), quiet))


def _exit_with_parent() -> None:
    """In a worker of :func:`train_many`: exit as soon as the driver process is gone.

    A driver killed by a signal that its workers do not receive (``kill PID``, a
    scheduler ending the job) would otherwise leave them training on, writing into
    run folders that a new sweep may be using. The watchdog waits on the parent's
    sentinel; the run folder it leaves has no ``summary.json``, so a re-run trains it
    again.
    """
    import multiprocessing
    import os
    import threading

    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        parent.join()
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
