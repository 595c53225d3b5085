"""Gymnasium adapters: shield an environment, or every sub-environment of a vector env.

The agent's action is filtered at the true state (``env.unwrapped.state``)
with the episode's specification (``env.unwrapped.safety``); the plant only
ever receives the safe action. ``info["shield"]`` reports what happened.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorActionWrapper, VectorEnv, VectorWrapper

from safe_envs.errors import ConfigurationError, check_bool, check_range
from safe_envs.interface import check_env, plant_with_spec
from safe_envs.spec import SafetySpec
from safe_envs.vector import NativeVectorEnv, stack_infos
from wrappers.filter import BatchFilterResult, FilterResult
from wrappers.registry import Shield, check_shield, make_shield, refuse_uncertified_env

__all__ = ["CBFSafetyWrapper", "VectorCBFSafetyWrapper", "shield_info"]


def _check_plant(env: gym.Env) -> None:
    """The shield must see the plant's own action units: no action wrapper in between."""
    if not isinstance(env.action_space, spaces.Box):
        raise ConfigurationError(
            f"the shield needs a Box action space, got {type(env.action_space).__name__}"
        )
    inner = env
    while isinstance(inner, gym.Wrapper):
        if isinstance(inner, gym.ActionWrapper):
            raise ConfigurationError(
                f"{type(inner).__name__} sits between the shield and the plant and would change "
                "the filtered action; apply action wrappers outside the shield"
            )
        inner = inner.env
    plant_with_spec(
        env, "a shielded env must expose its true state and a SafetySpec (see safe_envs.spec)"
    )


class ShieldInfo(dict):
    """The ``info["shield"]`` dict: a fresh snapshot per step, treated as read-only.

    ``copy.deepcopy`` returns it as is: vector envs (SB3's ``DummyVecEnv``)
    deep-copy every step's infos, and copying this entry's arrays cost more
    than the shield itself. Every step builds a new one, so sharing is safe.
    """

    def __deepcopy__(self, memo: dict[int, Any]) -> ShieldInfo:
        return self


def shield_info(
    result: FilterResult, solve_time: bool = True, uncertified: tuple[str, ...] = ()
) -> dict[str, Any]:
    """The ``info["shield"]`` entry for one filter decision (timing optional: it is wall time).

    ``uncertified``: the spec's reasons (``SafetySpec.uncertified``), reported as one
    ``"; "``-joined string (``""`` for a certified configuration).
    """
    return _shield_info(result, solve_time, "; ".join(uncertified))


def _shield_info(result: FilterResult, solve_time: bool, uncertified: str) -> ShieldInfo:
    """:func:`shield_info` with the reasons already joined (the wrapper's per-step path)."""
    fallback, values, slack = result.fallback, result.values, result.slack
    info = ShieldInfo(  # the entries of FilterResult's properties, read once
        intervened=result.intervened,
        feasible=result.feasible,
        correction_norm=result.correction_norm,
        min_barrier=float(min(values)) if values else math.inf,
        fallback=fallback or "",
        fallback_used=fallback is not None,
        backend=result.backend,
        proposed_action=result.proposed,
        safe_action=result.action,
        max_slack=max(slack) if slack else 0.0,
        uncertified=uncertified,
    )
    if solve_time:
        info["solve_time_us"] = 1e6 * result.solve_time
    return info


def _penalty(result: FilterResult, weight: float, low: np.ndarray, high: np.ndarray) -> float:
    """``weight ||u_safe - u_proposed||^2``; a non-finite proposal costs the box diameter."""
    corr = result.correction_norm
    if not math.isfinite(corr):
        diameter = high - low
        return weight * float(diameter @ diameter)
    return weight * corr * corr


#: the wrappers' own arguments: what a misspelled shield option may have meant
_WRAPPER_ARGS = ("shield", "correction_penalty", "report_solve_time")


class CBFSafetyWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Shield an environment: every action passes through a safety filter first.

    Args:
        env: an environment whose ``unwrapped`` exposes ``state`` and ``safety``.
        shield: a registered shield name (``"cbf"``, the default) or a factory
            ``spec -> shield``.
        correction_penalty: ``w >= 0``; the reward becomes
            ``r - w ||u_safe - u_proposed||^2`` (a non-finite proposal is charged
            the squared diameter of the action box).
        report_solve_time: put the filter's wall time in ``info["shield"]``. It is
            the only entry that is not a function of the seed, so Gymnasium's
            determinism check (which compares infos) needs ``False``.
        **filter_options: passed to the shield (e.g. ``alpha``, ``robust``, ``relax``).

    The shield's name, its option names and every option value that does not depend
    on the spec are checked here (:func:`wrappers.registry.check_shield`), so a
    misspelling fails at construction with a did-you-mean, not at the first
    ``reset()``; the shield itself is built from the episode's spec.

    The filter is rebuilt when the episode's specification changes (ArmReach
    samples a new layout each reset). ``info["shield"]`` holds ``intervened``,
    ``feasible``, ``correction_norm``, ``min_barrier``, ``fallback`` (``""`` or
    the reason), ``fallback_used``, ``backend``, ``proposed_action``,
    ``safe_action``, ``max_slack``, ``uncertified`` (``""``, or why the env's
    configuration lies outside its certified region: it was built with
    ``allow_uncertified=True``) and (unless disabled) ``solve_time_us``.

    Pickling (``pickle``, ``copy.deepcopy``, subprocess vector envs) drops the
    filter and rebuilds it from the episode's spec.

    Example:
        >>> import gymnasium as gym, safe_envs
        >>> from wrappers import CBFSafetyWrapper
        >>> env = CBFSafetyWrapper(gym.make("safe_envs/AdaptiveCruise-v0"), alpha=2.0)
        >>> _ = env.reset(seed=0)
        >>> _, _, _, _, info = env.step(env.action_space.high)
        >>> sorted(info["shield"])[:3]
        ['backend', 'correction_norm', 'fallback']
    """

    def __init__(
        self,
        env: gym.Env,
        shield: str | Any = "cbf",
        correction_penalty: float = 0.0,
        report_solve_time: bool = True,
        **filter_options: Any,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            shield=shield,
            correction_penalty=correction_penalty,
            report_solve_time=report_solve_time,
            **filter_options,
        )
        check_env("CBFSafetyWrapper", env)
        gym.Wrapper.__init__(self, env)
        self.report_solve_time = check_bool("report_solve_time", report_solve_time)
        self._plant = env.unwrapped  # read state and spec without walking the wrapper chain
        _check_plant(env)
        self.correction_penalty = check_range("correction_penalty", correction_penalty, 0.0)
        check_shield(shield, filter_options, owner="CBFSafetyWrapper", also=_WRAPPER_ARGS)
        refuse_uncertified_env("CBFSafetyWrapper", self._plant, shield, filter_options)
        self.shield_name = (
            shield if isinstance(shield, str) else getattr(shield, "__name__", "custom")
        )
        self._factory = shield
        self._options = dict(filter_options)
        self._spec: SafetySpec | None = None
        self._spec_warnings = ""  # "; ".join(self._spec.uncertified)
        self.filter: Shield | None = None
        self.last_result: FilterResult | None = None
        box: spaces.Box = env.action_space  # type: ignore[assignment]
        self._low = np.asarray(box.low, dtype=np.float64)
        self._high = np.asarray(box.high, dtype=np.float64)
        self._sync_filter(try_only=True)

    def _sync_filter(self, try_only: bool = False) -> None:
        try:
            spec = self._plant.safety  # type: ignore[attr-defined]
        except RuntimeError:  # the spec may only exist after the first reset
            if try_only:
                return
            raise
        if spec is not self._spec:
            self.filter = make_shield(self._factory, spec, **self._options)
            self._spec = spec
            self._spec_warnings = "; ".join(spec.uncertified)  # (a spec is frozen)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env and (if its specification changed) rebuild the filter."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._sync_filter()
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Filter ``action`` at the true state, step with the safe action, report in info."""
        if self.filter is None:
            raise RuntimeError("call reset() before step()")
        result = self.filter.filter(self._plant.state, action)  # type: ignore[attr-defined]
        obs, reward, terminated, truncated, info = self.env.step(result.action)
        if self.correction_penalty:
            reward = float(reward) - _penalty(
                result, self.correction_penalty, self._low, self._high
            )
        # each step's info is fresh; the filter exists only with its spec (_sync_filter)
        info["shield"] = _shield_info(result, self.report_solve_time, self._spec_warnings)
        self.last_result = result
        return obs, reward, terminated, truncated, info

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.update(filter=None, _spec=None, last_result=None)  # rebuilt from the spec on load
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._sync_filter(try_only=True)


def _object_array(n: int, value: str) -> np.ndarray:
    out = np.empty(n, dtype=object)
    out.fill(value)
    return out


class VectorCBFSafetyWrapper(VectorWrapper):
    """Shield every sub-environment of a vector env.

    **Native vector envs** (:class:`safe_envs.vector.NativeVectorEnv`, what
    ``gym.make_vec(env_id, n)`` returns for an env that declares one): the
    whole batch is filtered at the true states (``env.unwrapped.states``) in
    one :meth:`~wrappers.filter.SafetyFilter.filter_batch` call with the spec
    the sub-environments share (``env.unwrapped.safety``); sub-environments
    with specs of their own (``safety is None``, each episode its layout) are
    filtered in one call with the env's spec over extended states
    (``env.unwrapped.batched_safety()``), where it declares one, else with one
    filter per spec.
    Shields without ``filter_batch`` (today ``clf_cbf``, ``hj`` and
    ``hj_cbf``) are called once per sub-environment. ``infos["shield"]``
    holds, per key of :class:`CBFSafetyWrapper`'s ``info["shield"]``, one
    entry per sub-environment with its ``"_" + key`` mask, and
    ``infos["_shield"]`` says which sub-environments were stepped: exactly
    what ``gym.make_vec(id, n, vectorization_mode="sync",
    wrappers=[CBFSafetyWrapper])`` reports (a test compares them): each
    entry as the single wrapper reports it (non-finite proposals, infeasible
    rows and fallbacks with their reasons and backends), and a sub-environment
    that the step autoresets (its action is ignored) masked out (no
    ``"shield"`` key at all when every one of them resets).
    ``solve_time_us`` is the batch's wall time shared equally by its rows. The string
    columns that every row shares (``fallback`` when the batch answered every row
    itself, ``uncertified``) are read-only arrays reused from step to step (their
    values are the step's).

    **SyncVectorEnv**: each sub-environment's action is filtered at its own
    true state and specification, one :class:`CBFSafetyWrapper` filter per
    sub-environment; the shield's info arrives batched as
    ``infos["shield"][key]`` arrays. For ``AsyncVectorEnv``
    (sub-environments in other processes) shield each sub-environment instead:
    ``gym.make_vec(id, n, vectorization_mode="async", wrappers=[CBFSafetyWrapper])``.

    Args:
        env: the vector env.
        shield: a registered shield name (``"cbf"``, the default) or a factory
            ``spec -> shield``.
        correction_penalty: ``w >= 0``; each reward becomes ``r - w ||u_safe - u_proposed||^2``
            (as :class:`CBFSafetyWrapper`'s).
        report_solve_time: put ``solve_time_us`` in the infos (native vector envs).
        **filter_options: passed to the shield (checked here, as by :class:`CBFSafetyWrapper`).

    Example:
        >>> import gymnasium as gym, numpy as np, safe_envs
        >>> from wrappers import VectorCBFSafetyWrapper
        >>> envs = VectorCBFSafetyWrapper(gym.make_vec("safe_envs/AdaptiveCruise-v0", 64))
        >>> _ = envs.reset(seed=0)
        >>> _, _, _, _, infos = envs.step(np.ones((64, 1)))
        >>> infos["shield"]["safe_action"].shape, bool(infos["_shield"].all())
        ((64, 1), True)
    """

    def __init__(
        self,
        env: VectorEnv,
        shield: str | Any = "cbf",
        correction_penalty: float = 0.0,
        report_solve_time: bool = True,
        **filter_options: Any,
    ) -> None:
        check_env("VectorCBFSafetyWrapper", env, vector=True)
        super().__init__(env)
        self.correction_penalty = check_range("correction_penalty", correction_penalty, 0.0)
        self.report_solve_time = check_bool("report_solve_time", report_solve_time)
        check_shield(shield, filter_options, owner="VectorCBFSafetyWrapper", also=_WRAPPER_ARGS)
        # a native vector env's configuration is its single env's (sub-envs: their wrappers')
        plant = getattr(env.unwrapped, "single_env", None)
        refuse_uncertified_env("VectorCBFSafetyWrapper", plant, shield, filter_options)
        self._factory = shield
        self._options = dict(filter_options)
        self.last_result: Any = None
        base = env.unwrapped
        self._native = isinstance(base, NativeVectorEnv)
        if self._native:
            box = base.single_action_space
            if not isinstance(box, spaces.Box):
                raise ConfigurationError(
                    f"the shield needs a Box action space, got {type(box).__name__}"
                )
            inner: Any = env
            while isinstance(inner, VectorWrapper):
                if isinstance(inner, VectorActionWrapper):
                    raise ConfigurationError(
                        f"{type(inner).__name__} sits between the shield and the plant and would "
                        "change the filtered action; apply action wrappers outside the shield"
                    )
                inner = inner.env
            self._low = np.asarray(box.low, dtype=np.float64)
            self._high = np.asarray(box.high, dtype=np.float64)
            self._shields: dict[int, tuple[SafetySpec, Shield]] = {}
            self._columns: dict[tuple[int, str], np.ndarray] = {}
            return
        sub_envs = getattr(base, "envs", None)
        if sub_envs is None:
            raise ConfigurationError(
                f"{type(base).__name__} keeps its sub-environments out of process; "
                "shield each one instead: gym.make_vec(id, n, wrappers=[CBFSafetyWrapper])"
            )
        self._sub_shields = [
            CBFSafetyWrapper(e, shield, correction_penalty, **filter_options) for e in sub_envs
        ]

    @property
    def filter(self) -> Shield | None:
        """The shield of the spec the native sub-environments share (``None`` before a step)."""
        if not self._native or len(self._shields) != 1:
            return None
        return next(iter(self._shields.values()))[1]

    def _shield_for(self, spec: SafetySpec) -> Shield:
        """The shield of ``spec``, built on first use (the cache keeps the specs in use)."""
        entry = self._shields.get(id(spec))
        if entry is None or entry[0] is not spec:
            entry = (spec, make_shield(self._factory, spec, **self._options))
            self._shields[id(spec)] = entry
        return entry[1]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the vector env and rebuild the sub-filters whose specs changed."""
        obs, infos = self.env.reset(seed=seed, options=options)
        if not self._native:
            for s in self._sub_shields:
                s._sync_filter()
        return obs, infos

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Filter every sub-environment's action, then step them all."""
        if not self._native:
            return self._step_per_env(actions)
        base: NativeVectorEnv = self.env.unwrapped  # type: ignore[assignment]
        n = base.num_envs
        U = np.asarray(actions, dtype=np.float64)
        if U.shape != (n, *self._low.shape):
            raise ValueError(f"actions must have shape {(n, *self._low.shape)}, got {U.shape}")
        X = base.states
        stepped = ~base.autoresetting  # the others reset this step: their actions are ignored
        spec = base.safety
        if spec is not None:
            result, safe, shield_infos = self._filter_one_spec(spec, X, U)
        else:
            result, safe, shield_infos = self._filter_per_env_specs(base, X, U)
        self.last_result = result
        obs, rewards, terminated, truncated, infos = self.env.step(safe)
        if self.correction_penalty:
            rewards = rewards - np.where(stepped, self._charges(shield_infos), 0.0)
        infos = dict(infos)
        if stepped.any():  # (as SyncVectorEnv: no key where no sub-environment reported it)
            for key in list(shield_infos):
                shield_infos["_" + key] = stepped.copy()  # one mask each, as SyncVectorEnv
            infos["shield"], infos["_shield"] = shield_infos, stepped
        return obs, rewards, terminated, truncated, infos

    def _filter_one_spec(
        self, spec: SafetySpec, X: np.ndarray, U: np.ndarray
    ) -> tuple[Any, Any, dict[str, Any]]:
        """``(result, safe actions, shield infos)`` under the one spec every sub-env shares."""
        n = U.shape[0]
        self._shields = {id(spec): self._shields[id(spec)]} if id(spec) in self._shields else {}
        shield = self._shield_for(spec)
        if hasattr(shield, "filter_batch"):
            result = shield.filter_batch(X, U)
            infos = self._batch_infos(
                result, U, self._constant_column(n, "; ".join(spec.uncertified))
            )
            return result, result.actions, infos
        results = [shield.filter(x, u) for x, u in zip(X, U, strict=True)]
        safe, infos = self._loop_infos(results, [spec] * n)
        return results, safe, infos

    def _filter_per_env_specs(
        self, base: NativeVectorEnv, X: np.ndarray, U: np.ndarray
    ) -> tuple[Any, Any, dict[str, Any]]:
        """``(result, safe actions, shield infos)`` with a spec per sub-env (its layout's).

        One batched call where the env offers its specs batched (the layouts as data of
        one spec), else one filter call per sub-env.
        """
        n = U.shape[0]
        specs = [base.sub_safety(i) for i in range(n)]
        batched = base.batched_safety()
        keep = {id(s) for s in specs} | ({id(batched[0])} if batched else set())
        self._shields = {k: v for k, v in self._shields.items() if k in keep}
        layout_shield = self._shield_for(batched[0]) if batched else None
        if batched is not None and hasattr(layout_shield, "filter_batch"):
            result = layout_shield.filter_batch(batched[1], U)  # type: ignore[union-attr]
            reasons = self._constant_column(n, "")
            if any(s.uncertified for s in specs):
                reasons = reasons.copy()
                for i, s in enumerate(specs):
                    if s.uncertified:
                        reasons[i] = "; ".join(s.uncertified)
            return result, result.actions, self._batch_infos(result, U, reasons)
        results = [self._shield_for(s).filter(x, u) for s, x, u in zip(specs, X, U, strict=True)]
        safe, infos = self._loop_infos(results, specs)
        return results, safe, infos

    def _charges(self, shield_infos: dict[str, Any]) -> np.ndarray:
        """The correction penalty of each sub-env, as :func:`_penalty` charges one env.

        ``w |du|^2``, the box diameter squared where the correction is undefined (a huge
        proposal costs inf).
        """
        corr = shield_infos["correction_norm"]
        diameter = self._high - self._low
        w = self.correction_penalty
        with np.errstate(over="ignore"):
            return np.where(np.isfinite(corr), w * corr * corr, w * float(diameter @ diameter))

    def _batch_infos(
        self, result: BatchFilterResult, U: np.ndarray, uncertified: np.ndarray
    ) -> dict[str, Any]:
        """The per-key arrays of :func:`shield_info` from one ``filter_batch`` result."""
        n = U.shape[0]
        values = result.barrier_values
        min_barrier = np.full(n, math.inf)
        for j in range(values.shape[1]):  # columns: a reduction along a short axis is slow
            np.minimum(min_barrier, values[:, j], out=min_barrier)
        feasible = result.feasible.copy()
        fallback = self._constant_column(n, "")
        if result.details:
            fallback = fallback.copy()
        slack = np.zeros(n)
        for i, res in result.details.items():  # rows the single-state path answered
            feasible[i] = res.feasible
            min_barrier[i] = res.min_barrier
            fallback[i] = res.fallback or ""
            slack[i] = max(res.slack) if res.slack else 0.0
        out = {
            "intervened": result.intervened,
            "feasible": feasible,
            "correction_norm": result.correction_norm,
            "min_barrier": min_barrier,
            "fallback": fallback,
            "fallback_used": result.fallback,
            "backend": result.backends(),
            "proposed_action": U.copy(),
            "safe_action": result.actions.copy(),
            "max_slack": slack,
            "uncertified": uncertified,
        }
        if self.report_solve_time:
            out["solve_time_us"] = np.full(n, 1e6 * result.solve_time / n)
        return out

    def _constant_column(self, n: int, value: str) -> np.ndarray:
        """A read-only ``(n,)`` object array of ``value``, built once and shared by the steps.

        The batch's string columns (``fallback``, ``uncertified``) are the same every step
        unless a row says otherwise; building a new object array each step costs a
        reference count per row, a large part of the batched shield's own time.
        Read-only, so a consumer that keeps a step's infos keeps that step's values (a
        row that differs gets a copy).
        """
        key = (n, value)
        column = self._columns.get(key)
        if column is None:
            if len(self._columns) > 8:  # (a few specs' reasons at most; never grows unbounded)
                self._columns.clear()
            column = self._columns[key] = _object_array(n, value)
            column.flags.writeable = False
        return column

    def _loop_infos(
        self, results: list[FilterResult], specs: list[SafetySpec]
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Safe actions and batched :func:`shield_info` of one filter call per sub-environment."""
        per_env = [
            shield_info(r, self.report_solve_time, s.uncertified)
            for r, s in zip(results, specs, strict=True)
        ]
        return np.stack([r.action for r in results]), stack_infos(per_env)

    def _step_per_env(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """``SyncVectorEnv``: filter each sub-environment's action, then step them all."""
        actions = np.asarray(actions, dtype=np.float64)
        safe = np.empty_like(actions)
        results = []
        for i, s in enumerate(self._sub_shields):
            s._sync_filter()  # a sub-env may have auto-reset with a new layout
            res = s.filter.filter(s.env.unwrapped.state, actions[i])  # type: ignore[union-attr,attr-defined]
            safe[i] = res.action
            results.append(res)
        obs, rewards, terminated, truncated, infos = self.env.step(safe)
        penalty = self._sub_shields[0].correction_penalty
        if penalty:
            low, high = self._sub_shields[0]._low, self._sub_shields[0]._high
            rewards = rewards - np.array([_penalty(r, penalty, low, high) for r in results])
        per_env = [
            shield_info(r, True, s._spec.uncertified if s._spec is not None else ())
            for r, s in zip(results, self._sub_shields, strict=True)
        ]
        infos = dict(infos)
        infos["shield"] = {key: np.array([p[key] for p in per_env]) for key in per_env[0]}
        self.last_result = results
        return obs, rewards, terminated, truncated, infos

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        if self._native:
            state["_shields"] = {}  # rebuilt from the specs on the next step
            state["_columns"] = {}
        state["last_result"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self._native:
            self.__dict__.setdefault("_columns", {})  # (pickled before the columns existed)
