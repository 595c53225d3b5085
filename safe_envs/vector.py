"""Native vector environments: every sub-environment stepped at once, in numpy.

``gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point")``
returns the env's :class:`NativeVectorEnv` subclass (where the env declares
one, see ``safe_envs.ENV_IDS``): a :class:`gymnasium.vector.VectorEnv` whose
physics, rewards, costs and resets the env module computes for all ``N``
sub-environments with whole-array operations. This module holds what does not
depend on the env:

* **seeding as** :class:`~gymnasium.vector.SyncVectorEnv` **does it**: each
  sub-environment owns a :class:`numpy.random.Generator`; ``reset(seed=s)``
  seeds sub-environment ``i`` with ``s + i`` (a list gives one seed each,
  ``None`` keeps the generators, creating unseeded ones on first use), exactly
  as ``gym.Env.reset`` seeds its ``np_random``, so sub-environment ``i`` of a
  native vector env and a single env reset with seed ``s + i`` draw the same
  numbers, in the same order, when the env module consumes its generator as
  the single env consumes its own;
* **autoreset** in :attr:`gymnasium.vector.AutoresetMode.NEXT_STEP` mode (the
  Gymnasium 1.x default): the step after a sub-environment terminates or
  truncates resets it instead (its action is ignored, its reward is ``0``,
  ``terminated`` and ``truncated`` are false and its info is the reset's);
* **the time limit**: ``max_episode_steps`` (the registration's, passed by
  ``make_vec``) truncates an episode after that many steps, as
  :class:`~gymnasium.wrappers.TimeLimit` does around a single env;
* **infos** in Gymnasium's vector convention: ``infos[key]`` holds one entry
  per sub-environment (arrays of the dtype and shape ``SyncVectorEnv`` builds
  from the single env's values) and ``infos["_" + key]`` the boolean mask of
  the sub-environments that reported it;
* ``reset(options={"reset_mask": mask})`` resets only the masked
  sub-environments (as ``SyncVectorEnv`` does).

A subclass implements three methods on *groups* of sub-environments (a
``slice(None)`` for all of them, the common case, or an array of indices):
:meth:`NativeVectorEnv._reset_group`, :meth:`NativeVectorEnv._step_group`
and :meth:`NativeVectorEnv._observations`; and the two properties the shields
read, :attr:`NativeVectorEnv.states` (the true states, one row per
sub-environment) and :attr:`NativeVectorEnv.safety` (the
:class:`~safe_envs.spec.SafetySpec` the sub-environments share, or ``None``,
then :meth:`NativeVectorEnv.sub_safety` gives each one's, and
:meth:`NativeVectorEnv.batched_safety` may give one spec over extended states
that covers them all).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import numba
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from safe_envs.errors import ConfigurationError
from safe_envs.spec import SafetySpec

__all__ = ["Group", "NativeVectorEnv", "merge_infos", "stack_infos"]

Array = NDArray[np.float64]

#: a group of sub-environments: ``slice(None)`` (all) or an index array
Group = slice | NDArray[np.intp]
_ALL = slice(None)


def _check_count(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ConfigurationError(f"{name}={value!r} must be an integer >= {low}")
    return int(value)


@numba.njit(cache=True, nogil=True)
def _next_doubles(next_double: Any, states: NDArray[np.uint64], count: int, out: Array) -> None:
    """``out[p, c]``: the ``c``-th of ``count`` draws of bit generator ``states[p]``.

    ``next_double`` and ``states`` are the bit generators' own C interface
    (:attr:`numpy.random.BitGenerator.ctypes`: the function ``Generator.random`` calls
    once per number, and each generator's state address; numpy's documented way to draw
    from compiled code, see the numba example in numpy's "Extending" guide). Advances
    each generator exactly as ``Generator.random(count)`` does.
    """
    for p in range(states.shape[0]):
        if states[p] != 0:  # (0: not a PCG64 state; the caller draws that row itself)
            for c in range(count):
                out[p, c] = next_double(states[p])


@functools.cache
def _pcg64_next_double() -> Any:
    """PCG64's ``next_double`` C function (one static function for every PCG64 instance)."""
    return np.random.PCG64(0).ctypes.next_double


def merge_infos(num_envs: int, parts: Sequence[tuple[Group, Mapping[str, Any]]]) -> dict[str, Any]:
    """Gymnasium's vector infos from per-group infos.

    Args:
        num_envs: the number of sub-environments.
        parts: ``(group, infos)`` pairs with disjoint groups; each ``infos`` maps a key
            to an array with one row per member of its group (or to such a dict, merged
            recursively as :meth:`gymnasium.vector.VectorEnv._add_info` does).

    Returns:
        ``{key: (num_envs, ...) array, "_" + key: (num_envs,) bool mask}``: rows of
        sub-environments outside every group that reported a key are zero (``None``
        for object arrays) and masked out.
    """
    out: dict[str, Any] = {}
    if len(parts) == 1 and isinstance(parts[0][0], slice):  # every sub-environment reported
        everyone = np.ones(num_envs, dtype=np.bool_)
        for key, value in parts[0][1].items():
            out[key] = merge_infos(num_envs, [(_ALL, value)]) if isinstance(value, dict) else value
            out["_" + key] = everyone.copy()
        return out
    keys: list[str] = []
    for _, infos in parts:
        keys.extend(k for k in infos if k not in keys)
    for key in keys:
        present = [(g, infos[key]) for g, infos in parts if key in infos]
        first = present[0][1]
        if isinstance(first, dict):
            out[key] = merge_infos(num_envs, present)
        elif len(present) == 1 and isinstance(present[0][0], slice):
            out[key] = first
        else:
            first = np.asarray(first)
            if first.dtype == object:
                array = np.full((num_envs,) + first.shape[1:], None, dtype=object)
            else:
                array = np.zeros((num_envs,) + first.shape[1:], dtype=first.dtype)
            for group, values in present:
                array[group] = values
            out[key] = array
        mask = np.zeros(num_envs, dtype=np.bool_)
        for group, _ in present:
            mask[group] = True
        out["_" + key] = mask
    return out


def stack_infos(infos: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Single-env infos (one dict per sub-environment) as one array per key.

    The dtypes ``SyncVectorEnv`` builds from the single env's values
    (:meth:`gymnasium.vector.VectorEnv._add_info`): a Python ``int``, ``float`` or
    ``bool`` or a numpy scalar gives an array of its type, an array a stack of them,
    anything else an object array.
    """
    out: dict[str, Any] = {}
    for key, first in infos[0].items():
        values = [info[key] for info in infos]
        if type(first) in (int, float, bool) or isinstance(first, np.number):
            out[key] = np.array(values, dtype=type(first))
        elif isinstance(first, np.ndarray):
            out[key] = np.stack(values)
        else:
            array = np.empty(len(values), dtype=object)
            array[:] = values
            out[key] = array
    return out


class NativeVectorEnv(VectorEnv):
    """Base of the package's native vector envs (module docstring).

    Args:
        num_envs: the number of sub-environments, ``>= 1``.
        single_observation_space: one sub-environment's observation space.
        single_action_space: one sub-environment's action space.
        max_episode_steps: the time limit in steps (``None``: none).
        metadata: the single env's metadata (``autoreset_mode`` is added).
    """

    def __init__(
        self,
        num_envs: int,
        single_observation_space: spaces.Space,
        single_action_space: spaces.Space,
        max_episode_steps: int | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        self.num_envs = _check_count("num_envs", num_envs, 1)
        self.max_episode_steps = (
            None
            if max_episode_steps is None
            else _check_count("max_episode_steps", max_episode_steps, 1)
        )
        self.single_observation_space = single_observation_space
        self.single_action_space = single_action_space
        self.observation_space = batch_space(single_observation_space, self.num_envs)
        self.action_space = batch_space(single_action_space, self.num_envs)
        self.metadata = {**dict(metadata or {}), "autoreset_mode": AutoresetMode.NEXT_STEP}
        self.render_mode = None
        n = self.num_envs
        self._generators: list[np.random.Generator | None] = [None] * n
        self._seeds: list[int | None] = [None] * n
        # random_draws' C view of each generator: its state address and the generator it
        # belongs to (a re-seeded sub-environment has a new one); never copied or pickled
        self._draw_states = np.zeros(n, dtype=np.uint64)
        self._draw_owners: list[np.random.Generator | None] = [None] * n
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._action_shape = (n, *(single_action_space.shape or ()))
        self._reset_once = False

    def _init_around(
        self, env_cls: type, num_envs: int, max_episode_steps: int | None, kwargs: dict[str, Any]
    ) -> Any:
        """Build the single env ``env_cls(**kwargs)`` and this vector env around its spaces.

        For a subclass's ``__init__``; the single env is kept as :attr:`single_env`
        (never stepped) and returned. Native vector envs do not render.
        """
        if kwargs.get("render_mode") is not None:
            raise ConfigurationError(
                f"render_mode={kwargs['render_mode']!r}: the native vector env does not render; "
                "use vectorization_mode='sync' or a single env to render"
            )
        env = env_cls(**kwargs)
        NativeVectorEnv.__init__(
            self, num_envs, env.observation_space, env.action_space, max_episode_steps, env.metadata
        )
        #: a single env with the same parameters (never stepped)
        self.single_env = env
        return env

    # ------------------------------------------------------------------ per-sub-env generators
    def generator(self, i: int) -> np.random.Generator:
        """Sub-environment ``i``'s generator (created unseeded on first use, as ``gym.Env``'s)."""
        rng = self._generators[i]
        if rng is None:
            rng, self._seeds[i] = seeding.np_random()
            self._generators[i] = rng
        return rng

    def random_draws(self, ids: Sequence[int] | NDArray[np.intp], count: int) -> Array:
        """``generator(i).random(count)`` for each sub-environment ``i`` of ``ids``.

        Returns shape ``(len(ids), count)``: the numbers those calls return, each
        generator advanced as they advance it (tested). For PCG64 generators (what
        :func:`gymnasium.utils.seeding.np_random` makes) one compiled pass draws them
        all (:func:`_next_doubles`) instead of one Python call per sub-environment;
        other bit generators get the calls. The compiled pass
        does not take the generators' locks (``Generator.random`` does): like the env
        itself, not for use from several threads at once.
        """
        ids = np.asarray(ids, dtype=np.intp).tolist()
        out = np.empty((len(ids), count))
        if not ids or count == 0:
            return out
        states, owners, slow = self._draw_states, self._draw_owners, []
        for p, i in enumerate(ids):
            rng = self.generator(i)
            if owners[i] is not rng:  # first draw from this generator: find its C state
                bits = rng.bit_generator
                owners[i] = rng
                states[i] = bits.ctypes.state_address if type(bits) is np.random.PCG64 else 0
            if states[i] == 0:
                slow.append(p)
        _next_doubles(_pcg64_next_double(), states[ids], count, out)  # skips the slow rows
        for p in slow:
            out[p] = self.generator(ids[p]).random(count)
        return out

    def __getstate__(self) -> dict[str, Any]:
        """Pickled and copied without :meth:`random_draws`' addresses (found again on use)."""
        state = self.__dict__.copy()
        state["_draw_states"] = np.zeros(self.num_envs, dtype=np.uint64)
        state["_draw_owners"] = [None] * self.num_envs
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore; a vector env pickled before :meth:`random_draws` existed gets its caches."""
        self.__dict__.update(state)
        if "_draw_states" not in state:
            self._draw_states = np.zeros(self.num_envs, dtype=np.uint64)
            self._draw_owners = [None] * self.num_envs

    @property  # type: ignore[misc]
    def np_random(self) -> tuple[np.random.Generator, ...]:  # type: ignore[override]
        """The sub-environments' generators (as ``SyncVectorEnv.np_random``)."""
        return tuple(self.generator(i) for i in range(self.num_envs))

    @property
    def np_random_seed(self) -> tuple[int | None, ...]:  # type: ignore[override]
        """The sub-environments' seeds (``-1``-free: ``None`` until a generator exists)."""
        for i in range(self.num_envs):
            self.generator(i)
        return tuple(self._seeds)

    def _seed_list(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(n)]
        seeds = list(seed)  # type: ignore[arg-type]
        if len(seeds) != n:
            raise ValueError(
                f"seed must be None, an int or a list of num_envs={n} seeds, got {len(seeds)}"
            )
        return seeds

    @property
    def autoresetting(self) -> NDArray[np.bool_]:
        """Which sub-environments the next :meth:`step` resets (their actions are ignored)."""
        return self._autoreset.copy()

    # ------------------------------------------------------------------ what a subclass provides
    @property
    def states(self) -> NDArray[np.float64]:
        """The true states, shape ``(num_envs, n)`` (a copy), in the single env's layout."""
        raise NotImplementedError

    @property
    def safety(self) -> SafetySpec | None:
        """The :class:`~safe_envs.spec.SafetySpec` every sub-environment shares, else ``None``."""
        raise NotImplementedError

    def sub_safety(self, i: int) -> SafetySpec:
        """Sub-environment ``i``'s current :class:`~safe_envs.spec.SafetySpec`."""
        shared = self.safety
        if shared is None:
            raise NotImplementedError(f"{type(self).__name__} must implement sub_safety")
        return shared

    def batched_safety(self) -> tuple[SafetySpec, NDArray[np.float64]] | None:
        """One spec covering every sub-environment at once, and the states it reads, or ``None``.

        For sub-environments whose specs differ (:attr:`safety` is ``None``), a spec over
        states extended by what distinguishes them (an episode's layout), whose barrier
        rows at sub-environment ``i``'s extended state are those of :meth:`sub_safety`
        ``(i)`` at its state: a shield can then filter the whole batch in one call.
        """
        return None

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Each sub-environment's attribute ``name`` (as ``SyncVectorEnv.get_attr``).

        What the sub-environments were built with (constructor parameters, spaces,
        the spec): :meth:`_sub_env_attributes` says where sub-environment ``i``'s live.
        """
        return tuple(getattr(self._sub_env_attributes(i), name) for i in range(self.num_envs))

    def _sub_env_attributes(self, i: int) -> Any:
        """An object with sub-environment ``i``'s parameters as attributes."""
        raise NotImplementedError

    def _reset_group(self, group: Group, options: dict[str, Any]) -> dict[str, Any]:
        """Reset the sub-environments of ``group``; return their infos (one row each)."""
        raise NotImplementedError

    def _step_group(
        self, group: Group, actions: np.ndarray
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], dict[str, Any]]:
        """Step ``group`` with ``actions`` (its rows): rewards, terminations, infos."""
        raise NotImplementedError

    def _observations(self) -> np.ndarray:
        """Every sub-environment's observation, shape ``(num_envs, ...)`` (a new array)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ the Gymnasium API
    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-environment (or those of ``options["reset_mask"]``).

        ``seed``: ``None``, an int (sub-environment ``i`` gets ``seed + i``) or one per
        sub-environment. The other ``options`` go to every reset sub-environment, as
        ``SyncVectorEnv`` passes them on (the user's dict is not modified).
        """
        seeds = self._seed_list(seed)
        if options is not None and not isinstance(options, Mapping):
            raise ConfigurationError(
                f"reset options must be a dict or None, got {type(options).__name__} {options!r}"
            )
        opts = dict(options or {})
        group: Group = _ALL
        if "reset_mask" in opts:
            mask = opts.pop("reset_mask")
            if not isinstance(mask, np.ndarray):
                raise TypeError(f"options['reset_mask'] must be a numpy array, got {type(mask)}")
            if mask.shape != (self.num_envs,):
                raise ValueError(
                    f"options['reset_mask'] must have shape ({self.num_envs},), got {mask.shape}"
                )
            if mask.dtype != np.bool_:
                raise TypeError(f"options['reset_mask'] must have dtype bool, got {mask.dtype}")
            if not mask.any():
                raise ValueError("options['reset_mask'] must contain at least one True value")
            if not mask.all():
                if not self._reset_once:
                    raise RuntimeError("the first reset() must reset every sub-environment")
                group = np.flatnonzero(mask)
        members = range(self.num_envs) if isinstance(group, slice) else group.tolist()
        for i in members:
            s = seeds[i]
            if s is not None:
                self._generators[i], self._seeds[i] = seeding.np_random(s)
        infos = self._reset_group(group, opts)
        self._elapsed[group] = 0
        self._autoreset[group] = False
        self._reset_once = True
        return self._observations(), merge_infos(self.num_envs, [(group, infos)])

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict]:
        """Step every sub-environment; those that ended on the last step are reset instead."""
        if not self._reset_once:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != self._action_shape:
            raise ValueError(f"actions must have shape {self._action_shape}, got {actions.shape}")
        n = self.num_envs
        rewards = np.zeros(n)
        terminated = np.zeros(n, dtype=np.bool_)
        parts: list[tuple[Group, Mapping[str, Any]]] = []
        if not self._autoreset.any():
            reward, term, infos = self._step_group(_ALL, actions)
            rewards[:] = reward
            terminated[:] = term
            self._elapsed += 1
            parts.append((_ALL, infos))
        else:
            resetting = np.flatnonzero(self._autoreset)
            stepping = np.flatnonzero(~self._autoreset)
            if stepping.size:
                reward, term, infos = self._step_group(stepping, actions[stepping])
                rewards[stepping] = reward
                terminated[stepping] = term
                self._elapsed[stepping] += 1
                parts.append((stepping, infos))
            parts.append((resetting, self._reset_group(resetting, {})))
            self._elapsed[resetting] = 0
        if self.max_episode_steps is not None:
            truncated = self._elapsed >= self.max_episode_steps
        else:
            truncated = np.zeros(n, dtype=np.bool_)
        np.logical_or(terminated, truncated, out=self._autoreset)
        return self._observations(), rewards, terminated, truncated, merge_infos(n, parts)

    def render(self) -> Any:
        """Not supported: render a single env (``gym.make(..., render_mode=...)``)."""
        raise NotImplementedError(
            f"{type(self).__name__} does not render; make a single env with a render_mode, or "
            "use gym.make_vec(..., vectorization_mode='sync', render_mode=...)"
        )
