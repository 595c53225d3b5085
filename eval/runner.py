"""Run a configuration (policy x shield x env) for a set of seeds and episodes.

A :class:`Configuration` names the env (id and kwargs), one or more policy
sources and a shield. Its *runs* are indexed by a seed:

- a trained agent is one run per training seed (the run folders of one sweep
  form one configuration), evaluated on that seed's episodes;
- a built-in policy is one run per evaluation seed.

Episode ``k`` of run seed ``s`` resets with ``episode_seed(s, k) = 1_000_000 +
1_000 s + k`` (disjoint from the seeds training uses), so every configuration
with the same run seeds sees the same layouts and lead-car draws: the
comparisons are paired, and the evaluation is deterministic given the seeds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from eval.metrics import Episode, summarize
from eval.policies import PolicySource, configuration_label, resolve_policy
from safe_envs.errors import ConfigurationError
from safe_envs.interface import safe_env

__all__ = [
    "Configuration",
    "Result",
    "Trace",
    "episode_seed",
    "evaluate_run_folders",
    "make_env",
    "run_configuration",
]


def episode_seed(run_seed: int, k: int) -> int:
    """The reset seed of episode ``k`` of run ``run_seed``."""
    return 1_000_000 + 1_000 * int(run_seed) + int(k)


@dataclass
class Configuration:
    """What to evaluate: the env, the policy (one source per run or one shared), the shield."""

    label: str
    env_id: str
    policies: list[PolicySource]
    shield: str = "none"
    shield_kwargs: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def runs(self, seeds: list[int]) -> list[tuple[int, PolicySource]]:
        """``(run seed, policy)`` pairs: trained agents by their seed, built-ins by ``seeds``."""
        if all(p.trained for p in self.policies):
            return [
                (int(p.seed if p.seed is not None else i), p) for i, p in enumerate(self.policies)
            ]
        return [(s, self.policies[0]) for s in seeds]


@dataclass
class Trace:
    """One episode step by step, for the figures.

    ``states`` has the reset state first; ``h``, ``actions``, ``intervened`` and
    ``violating`` (``info["cost"] > 0``: the steps the tables count as violations)
    one entry per step. ``signals`` are the env's
    :meth:`~safe_envs.interface.SafeEnv.trace_signals`, recorded at the reset
    and after every step (a signal the env only gives on steps has one entry
    fewer: it starts at ``t = dt``); ``layout`` is its
    :meth:`~safe_envs.interface.SafeEnv.report_layout` at the reset.
    """

    run_seed: int
    episode_seed: int
    dt: float
    h: list[float] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    intervened: list[bool] = field(default_factory=list)
    violating: list[bool] = field(default_factory=list)
    signals: dict[str, list[Any]] = field(default_factory=dict)
    layout: dict[str, Any] = field(default_factory=dict)

    def times(self, signal: str) -> np.ndarray:
        """The times (s) of ``signal``'s entries (aligned with the last step)."""
        n = len(self.signals.get(signal, ()))
        return (len(self.states) - n + np.arange(n)) * self.dt

    def violation_entries(self, signal: str) -> np.ndarray:
        """The indices of ``signal``'s entries at the violating steps (the state after each)."""
        steps = np.flatnonzero(np.asarray(self.violating, dtype=bool)) + 1
        return steps - (len(self.states) - len(self.signals.get(signal, ())))


@dataclass
class Result:
    """A configuration's episodes, its recorded traces and the env's report declarations.

    ``figures`` are the env's :meth:`~safe_envs.interface.SafeEnv.report_figures`,
    ``constraint_unit`` its :meth:`~safe_envs.interface.SafeEnv.constraint_unit`,
    ``success_definition`` its :meth:`~safe_envs.interface.SafeEnv.success_definition`
    and ``return_note`` its :meth:`~safe_envs.interface.SafeEnv.shield_return_note` for
    the configuration's policy (``None``: not declared).
    """

    config: Configuration
    episodes: list[Episode]
    traces: list[Trace]
    figures: tuple[Any, ...] = ()
    constraint_unit: str | None = None
    success_definition: str | None = None
    return_note: str | None = None


def make_env(
    env_id: str,
    env_kwargs: dict[str, Any],
    shield: str,
    shield_kwargs: dict[str, Any],
    render_mode: str | None = None,
) -> gym.Env:
    """``gym.make`` plus the shield; configuration errors name the culprit."""
    from wrappers import CBFSafetyWrapper

    try:
        env = gym.make(env_id, render_mode=render_mode, **env_kwargs)
    except gym.error.Error as exc:
        raise ConfigurationError(f"cannot make env {env_id!r}: {exc}") from None
    except TypeError as exc:
        raise ConfigurationError(f"bad --env-kwargs for {env_id}: {exc}") from None
    if shield != "none":
        env = CBFSafetyWrapper(env, shield, **shield_kwargs)
    return env


def run_configuration(
    config: Configuration,
    seeds: list[int],
    episodes: int,
    traces_per_run: int = 1,
    progress: Any = None,
) -> Result:
    """Evaluate ``config``: ``episodes`` per run; record the first ``traces_per_run`` of each.

    ``progress`` (a tqdm bar or ``None``) is advanced once per episode.
    """
    env = make_env(config.env_id, config.env_kwargs, config.shield, config.shield_kwargs)
    base: Any = safe_env(env)
    for source in config.policies:
        source.check_env(config.env_id, env)
    records, traces = [], []
    width = _box_width(env.action_space)
    for run_seed, source in config.runs(seeds):
        act = source.bind(env)
        for k in range(episodes):
            seed = episode_seed(run_seed, k)
            record = Episode(run_seed=run_seed, episode_seed=seed, action_width=width)
            trace = Trace(run_seed, seed, float(base.dt)) if k < traces_per_run else None
            obs, _ = env.reset(seed=seed)
            env.action_space.seed(seed)  # the random policy's draws
            if trace is not None:
                _snapshot(trace, base, None, reset=True)
            start = time.perf_counter()
            while True:
                action = act(obs)
                obs, reward, terminated, truncated, info = env.step(action)
                record.record(reward, info)
                if trace is not None:
                    _snapshot(trace, base, info, action)
                if terminated or truncated:
                    break
            record.wall_time_s = time.perf_counter() - start
            records.append(record)
            if trace is not None:
                traces.append(trace)
            if progress is not None:
                progress.update(1)
    figures, unit = base.report_figures(), base.constraint_unit()
    policy = "agent" if config.policies[0].trained else config.policies[0].name
    declared = base.success_definition(), base.shield_return_note(policy)
    env.close()
    return Result(config, records, traces, tuple(figures), unit, *declared)


def _box_width(space: Any) -> np.ndarray | None:
    """``high - low`` of a Box action space (``None`` for another space)."""
    if not isinstance(space, gym.spaces.Box):
        return None
    return np.asarray(space.high, dtype=float) - np.asarray(space.low, dtype=float)


def _snapshot(
    trace: Trace, base: Any, info: dict[str, Any] | None, action: Any = None, reset: bool = False
) -> None:
    trace.states.append(np.asarray(base.state, dtype=float))
    for name, value in base.trace_signals(info).items():
        trace.signals.setdefault(name, []).append(np.copy(value) if np.ndim(value) else value)
    if reset:
        trace.layout = dict(base.report_layout())
        return
    assert info is not None
    trace.h.append(float(info["min_constraint"]))
    shield = info.get("shield")
    executed = shield["safe_action"] if shield is not None else action
    trace.actions.append(np.atleast_1d(np.asarray(executed, dtype=float)))
    trace.intervened.append(bool(shield["intervened"]) if shield is not None else False)
    trace.violating.append(float(info.get("cost", 0.0)) > 0.0)


def evaluate_run_folders(
    env_id: str, folders: list[str], shield: str, episodes: int
) -> dict[str, Any]:
    """The run folders of one configuration (one per training seed) evaluated behind ``shield``.

    As ``python -m eval --compare FOLDER:SHIELD ...`` evaluates them: ``episodes``
    per folder, episode ``k`` of the folder with training seed ``s`` reset with
    :func:`episode_seed` ``(s, k)``; returns :func:`eval.metrics.summarize`'s summary.
    """
    sources = [resolve_policy(folder) for folder in folders]
    config = Configuration(configuration_label(sources[0], shield), env_id, sources, shield)
    result = run_configuration(config, [], episodes, traces_per_run=0)
    return summarize(result.episodes)
