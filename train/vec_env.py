"""Stable-Baselines3 on a Gymnasium vector env: the package's native vector envs in training.

``python -m train --vec-env native --n-envs 64`` trains on
``gym.make_vec(env_id, 64, vectorization_mode="vector_entry_point")`` (all 64
sub-environments stepped at once in numpy, :mod:`safe_envs.vector`), shielded
by :class:`~wrappers.gym_wrapper.VectorCBFSafetyWrapper` (one ``filter_batch``
call per step), through :class:`GymnasiumVecEnv`, an SB3
:class:`~stable_baselines3.common.vec_env.VecEnv` over any Gymnasium
``VectorEnv`` in ``NEXT_STEP`` autoreset mode.

What SB3 sees is what its ``DummyVecEnv`` of single envs (``make_vec_env``,
``Monitor`` inside the shield) gives it: a sub-environment that ends is reset
in the same step (its observation is the new episode's, the last one is in
``info["terminal_observation"]``, ``info["TimeLimit.truncated"]`` says whether
the time limit ended it), per-env info dicts with the env's keys and
``info["shield"]``, and at each episode's end ``info["episode"]`` with its
return (the env's own, before the shield's correction penalty, as ``Monitor``
records it), length and duration. ``seed(s)`` seeds sub-environment ``i`` with
``s + i``, as SB3 seeds a ``DummyVecEnv``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers.vector import RecordEpisodeStatistics
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from safe_envs.errors import ConfigurationError

__all__ = ["GymnasiumVecEnv", "make_native_vec_env", "split_infos"]


def split_infos(infos: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's vector infos (``infos[key]`` per env, ``infos["_" + key]`` masks) per env.

    Each env's dict holds the keys its mask marks, one-dimensional entries as Python
    scalars and the rest as arrays (what a single env's info holds); nested dicts
    (``info["shield"]``) are split the same way.
    """
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get("_" + key)
        members = range(n) if mask is None else np.flatnonzero(mask).tolist()
        if isinstance(value, dict):
            parts = split_infos(value, n)
            for i in members:
                out[i][key] = parts[i]
            continue
        array = np.asarray(value)
        rows = array.tolist() if array.ndim == 1 else list(array)
        for i in members:
            out[i][key] = rows[i]
    return out


class GymnasiumVecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a Gymnasium ``VectorEnv`` in ``NEXT_STEP`` autoreset mode.

    Args:
        env: the vector env (native or not; wrappers included). Ended sub-environments
            are reset at once with ``reset(options={"reset_mask": ...})``.
    """

    def __init__(self, env: gym.vector.VectorEnv) -> None:
        mode = env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.NEXT_STEP:
            raise ConfigurationError(
                f"GymnasiumVecEnv needs a vector env in NEXT_STEP autoreset mode, got {mode!r}"
            )
        self.env = env
        self._actions: np.ndarray | None = None
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self) -> np.ndarray:
        """Reset every sub-environment (with the seeds and options set since the last reset)."""
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if self._options[0] else None
        if any(o != self._options[0] for o in self._options):
            raise ConfigurationError("GymnasiumVecEnv resets every sub-environment alike")
        obs, infos = self.env.reset(seed=seeds, options=options)  # type: ignore[arg-type]
        self.reset_infos = split_infos(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Remember the actions for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step, then reset the sub-environments that ended (SB3's same-step reset)."""
        obs, rewards, terminated, truncated, infos = self.env.step(self._actions)
        dones = terminated | truncated
        per_env = split_infos(infos, self.num_envs)
        for i, (term, trunc) in enumerate(zip(terminated.tolist(), truncated.tolist(),
                                             strict=True)):  # fmt: skip
            per_env[i]["TimeLimit.truncated"] = trunc and not term
        if dones.any():
            ended = np.flatnonzero(dones).tolist()
            for i in ended:
                per_env[i]["terminal_observation"] = obs[i].copy()
                episode = per_env[i].get("episode")
                if episode is not None:  # Monitor's types
                    per_env[i]["episode"] = {
                        "r": float(episode["r"]),
                        "l": int(episode["l"]),
                        "t": float(episode["t"]),
                    }
            new_obs, reset_infos = self.env.reset(options={"reset_mask": dones})
            obs = np.array(obs, copy=True)
            obs[dones] = new_obs[dones]
            fresh = split_infos(reset_infos, self.num_envs)
            for i in ended:
                self.reset_infos[i] = fresh[i]
        return obs, rewards.astype(np.float32), dones, per_env

    def close(self) -> None:
        """Close the vector env."""
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Each sub-environment's attribute (``render_mode``: the vector env's)."""
        idx = list(self._get_indices(indices))
        if attr_name == "render_mode":
            return [self.env.render_mode] * len(idx)
        values = self.env.unwrapped.get_attr(attr_name)  # type: ignore[attr-defined]
        return [values[i] for i in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Not supported: the sub-environments share their parameters."""
        raise NotImplementedError(
            f"GymnasiumVecEnv cannot set {attr_name!r} on single sub-environments"
        )

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        """Not supported: there are no single sub-environment objects to call."""
        raise NotImplementedError(
            f"GymnasiumVecEnv cannot call {method_name!r} on single sub-environments"
        )

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """No sub-environment is a wrapped single env."""
        return [False] * len(list(self._get_indices(indices)))


def make_native_vec_env(
    env_id: str,
    n_envs: int,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    shield: str = "none",
    shield_options: dict[str, Any] | None = None,
    correction_penalty: float = 0.0,
) -> GymnasiumVecEnv:
    """The native vector env of ``env_id`` for SB3: episode statistics, the batched shield.

    ``RecordEpisodeStatistics`` sits below the shield, so ``info["episode"]`` holds the
    env's own return (as ``Monitor`` inside ``make_vec_env``'s shield does).

    Raises:
        ConfigurationError: ``env_id`` declares no native vector env.
    """
    spec = gym.spec(env_id)
    if spec.vector_entry_point is None:
        raise ConfigurationError(
            f"{env_id} has no native vector env (no vector_entry_point); "
            "use --vec-env dummy or subproc"
        )
    envs: gym.vector.VectorEnv = gym.make_vec(
        env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", **(env_kwargs or {})
    )
    envs = RecordEpisodeStatistics(envs)
    if shield != "none":
        from wrappers import VectorCBFSafetyWrapper

        envs = VectorCBFSafetyWrapper(
            envs, shield, correction_penalty=correction_penalty, **(shield_options or {})
        )
    venv = GymnasiumVecEnv(envs)
    if seed is not None:
        venv.seed(seed)
    return venv


def native_env_ids(ids: Sequence[str]) -> list[str]:
    """The ids among ``ids`` whose registration declares a native vector env."""
    return [i for i in ids if gym.spec(i).vector_entry_point is not None]
