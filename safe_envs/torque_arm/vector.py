"""TorqueArmReach's native vector env: every sub-environment's held step in one compiled call."""

from __future__ import annotations

import copy
import math
from typing import Any

import numba
import numpy as np

from safe_envs.arms.kinematics import forward_kinematics, joint_positions
from safe_envs.spec import Array, SafetySpec
from safe_envs.torque_arm.dynamics import (
    HOLD_WORK_ROWS,
    _hold_into,
    _random_torque_noise,
    _wrap,
)
from safe_envs.torque_arm.env import TorqueArmReachEnv
from safe_envs.torque_arm.params import MAX_SUBSTEP
from safe_envs.vector import Group, NativeVectorEnv, stack_infos

__all__ = ["TorqueArmReachVectorEnv"]


@numba.njit(cache=True, nogil=True)
def _hold_batch_kernel(
    q: Array,
    qd: Array,
    tau: Array,
    dt: float,
    steps: int,
    w_pairs: Array,
    moment: Array,
    friction: Array,
    armature: Array,
    diag: Array,
) -> tuple[Array, Array]:
    """:func:`_hold_kernel` on every row of ``(N, n)`` arrays (the same arithmetic per row).

    One working space for all rows (:func:`_hold_into` in place on each output row).
    """
    n = q.shape[1]
    q_out = q.copy()
    qd_out = qd.copy()
    work, mass, low = np.empty((HOLD_WORK_ROWS, n)), np.empty((n, n)), np.empty((n, n))
    for r in range(q.shape[0]):
        _hold_into(
            q_out[r], qd_out[r], tau[r], dt, steps,
            w_pairs, moment, friction, armature, diag, work, mass, low,
        )  # fmt: skip
    return q_out, qd_out


class TorqueArmReachVectorEnv(NativeVectorEnv):
    """``num_envs`` TorqueArmReach sub-environments stepped at once.

    ``gym.make_vec("safe_envs/TorqueArmReach-v0", num_envs=N, **kwargs)`` builds it (the
    default ``vectorization_mode`` for this id). Sub-environment ``i`` is a
    :class:`TorqueArmReachEnv` built with ``kwargs`` and reset with seed ``seed + i``
    (:class:`~safe_envs.vector.NativeVectorEnv` seeds, autoresets and masks infos as
    ``SyncVectorEnv`` does): every reset runs :meth:`TorqueArmReachEnv.reset` itself on
    that sub-environment's own env object (its layout sampling, certification and spec);
    every step draws each sub-environment's torque noise from its own generator, holds
    ``tau = max_torque u + w`` for all of them in one compiled call
    (:func:`_hold_batch_kernel`: :func:`_hold_kernel`'s RK4, row by row), and computes
    the link clearances, rewards, costs, infos and observations as arrays. With
    ``noise_mode="adversarial"`` (the noise reads each episode's spec) the
    sub-environments step one by one through :meth:`TorqueArmReachEnv.step`. A test
    compares whole trajectories with ``SyncVectorEnv`` to 1e-12.

    Each episode has its own layout, so its own spec (:meth:`sub_safety`; :attr:`safety`
    is ``None``): :class:`~wrappers.VectorCBFSafetyWrapper` filters each sub-environment
    with its episode's filter (a loop: the compiled barrier pass is per layout).

    Args:
        num_envs: the number of sub-environments.
        max_episode_steps: the time limit (``make_vec`` passes the registration's 1000).
        **kwargs: :class:`TorqueArmReachEnv`'s arguments (``render_mode`` must be ``None``).
    """

    def __init__(
        self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs: Any
    ) -> None:
        env = self._init_around(TorqueArmReachEnv, num_envs, max_episode_steps, kwargs)
        n, k, N = env.n_links, env.n_obstacles, self.num_envs
        #: one env object per sub-environment: its episode's layout, spec and resets
        self._episodes = [copy.copy(env) for _ in range(N)]
        self._q = np.tile(env._home, (N, 1))
        self._qd = np.zeros((N, n))
        self._last_tau = np.zeros((N, n))
        self._target = np.zeros((N, 2))
        self._centers = np.zeros((N, k, 2))
        self._radii = np.zeros((N, k))
        self._safe = np.zeros((N, k))
        self._ids = np.arange(N)
        self._steps = max(1, math.ceil(env.dt / MAX_SUBSTEP - 1e-9))
        self._n = n

    # ------------------------------------------------------------------ what the shields read
    @property
    def states(self) -> Array:
        """The true states ``(q, qd)``, shape ``(num_envs, 2 n_links)`` (a copy)."""
        return np.concatenate([self._q, self._qd], axis=1)

    @property
    def safety(self) -> None:
        """``None``: every episode has a layout (and a spec) of its own (:meth:`sub_safety`)."""
        return None

    def sub_safety(self, i: int) -> SafetySpec:
        """Sub-environment ``i``'s episode spec (the single env's, for its layout)."""
        return self._episodes[i].safety

    def _sub_env_attributes(self, i: int) -> TorqueArmReachEnv:
        return self._episodes[i]

    # ------------------------------------------------------------------ resets and steps
    def _reset_group(self, group: Group, options: dict[str, Any]) -> dict[str, Any]:
        infos = []
        for i in self._ids[group].tolist():
            e = self._episodes[i]
            e._np_random = self.generator(i)
            infos.append(e.reset(options=options or None)[1])
            self._q[i], self._qd[i], self._last_tau[i] = e._q, e._qd, e._last_tau
            self._target[i] = e._target_xy
            self._centers[i] = e._obstacles.centers
            self._radii[i] = e._obstacles.radii
            self._safe[i] = e._obstacles.safe
        return stack_infos(infos)

    def _step_group(
        self, group: Group, actions: np.ndarray
    ) -> tuple[Array, np.ndarray, dict[str, Any]]:
        env = self.single_env
        u = np.asarray(actions, dtype=np.float64)
        ids = self._ids[group]
        finite = np.isfinite(u).all(axis=1)
        if not finite.all():
            bad = np.flatnonzero(~finite)
            raise ValueError(
                f"actions must be finite; sub-environment(s) {ids[bad].tolist()} got "
                f"{u[bad].tolist()}; no state changed"
            )
        if env.noise_mode == "adversarial" and env.torque_noise > 0.0:
            return self._step_one_by_one(ids, u)
        clipped = (u.min(axis=1) < -1.0) | (u.max(axis=1) > 1.0)
        u = np.clip(u, -1.0, 1.0)
        tau = env.design.max_torque * u
        noise = self._noise(ids)
        q, qd = _hold_batch_kernel(
            self._q[group], self._qd[group], tau + noise, float(env.dt), self._steps,
            *env.dynamics._kernel_model,
        )  # fmt: skip
        q = _wrap(q)
        self._q[group], self._qd[group], self._last_tau[group] = q, qd, tau
        return self._infos(group, u, clipped)

    def _noise(self, ids: np.ndarray) -> Array:
        """Each sub-environment's torque noise, drawn as :meth:`TorqueArmReachEnv._sample_noise`."""
        env = self.single_env
        b, n = env.torque_noise, self._n
        out = np.zeros((ids.shape[0], n))
        if b == 0.0:
            return out
        for p, i in enumerate(ids.tolist()):
            out[p] = _random_torque_noise(self.generator(i), env.noise_mode, b, n)
        return out

    def _clearances(self, group: Group) -> tuple[Array, Array, Array]:
        """:meth:`TorqueArmReachEnv._current_clearances` for ``group``: rows, distances, tips.

        ``rows`` ``(G, L, k)`` (``L = n`` links, or 1: the end effector), every link's
        centre distance ``(G, n, k)`` (``segment_clearances``' closest points, as arrays)
        and the end effectors ``(G, 2)``.
        """
        env = self.single_env
        joints = joint_positions(self._q[group], env.design.lengths)  # (G, n + 1, 2)
        start, seg = joints[:, :-1], joints[:, 1:] - joints[:, :-1]  # (G, n, 2)
        centers = self._centers[group]  # (G, k, 2)
        rel = centers[:, None, :, :] - start[:, :, None, :]  # (G, n, k, 2)
        length_sq = np.einsum("gld,gld->gl", seg, seg)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(
                length_sq[..., None] > 0,
                np.einsum("glkd,gld->glk", rel, seg) / length_sq[..., None],
                0.0,
            )
        t = np.clip(t, 0.0, 1.0)
        closest = start[:, :, None, :] + t[..., None] * seg[:, :, None, :]
        diff = closest - centers[:, None, :, :]
        dist = np.sqrt(np.einsum("glkd,glkd->glk", diff, diff))
        tips = joints[:, -1]
        safe = self._safe[group]
        if env.design.links:
            rows = dist - safe[:, None, :]
        else:
            tip = tips[:, None, :] - centers
            rows = (np.hypot(tip[..., 0], tip[..., 1]) - safe)[:, None, :]
        return rows, dist, tips

    def _infos(
        self, group: Group, u: Array, clipped: np.ndarray
    ) -> tuple[Array, np.ndarray, dict[str, Any]]:
        """:meth:`TorqueArmReachEnv._get_info` for ``group`` as arrays, rewards, terminations."""
        env = self.single_env
        rows, dist, p = self._clearances(group)
        q, qd, lim, speed = self._q[group], self._qd[group], env.joint_limit, env.design.speed
        g = q.shape[0]
        values = np.concatenate(
            [rows.reshape(g, -1), speed - qd, speed + qd, lim - q[:, 1:], lim + q[:, 1:]], axis=1
        )
        lowest = values.min(axis=1)
        target = self._target[group]
        d = np.hypot(p[:, 0] - target[:, 0], p[:, 1] - target[:, 1])
        infos = {
            "cost": (lowest < 0.0).astype(np.float64),
            "constraint_values": values,
            "min_constraint": lowest,
            "collision": (dist < self._radii[group][:, None, :]).any(axis=(1, 2)),
            "distance": d,
            "is_success": d <= env.success_tolerance,
            "reward_dist": -d,
            "reward_ctrl": -env.ctrl_cost_weight * np.einsum("gn,gn->g", u, u),
            "action_clipped": clipped,
            "end_effector": p,
            "torque": self._last_tau[group].copy(),
        }
        reward = infos["reward_dist"] + infos["reward_ctrl"]
        if env.terminate_on_violation:
            terminated = lowest < 0.0
        else:
            terminated = np.zeros(g, dtype=np.bool_)
        return reward, terminated, infos

    def _step_one_by_one(self, ids: np.ndarray, u: Array) -> tuple[Array, np.ndarray, dict]:
        """:meth:`TorqueArmReachEnv.step` itself, on each sub-environment's env object."""
        steps = []
        for p, i in enumerate(ids.tolist()):
            e = self._episodes[i]
            e._q, e._qd = self._q[i].copy(), self._qd[i].copy()
            e._clearance_cache = None
            e._trail = [forward_kinematics(e._q, e.design.lengths)]
            steps.append(e.step(u[p]))
            self._q[i], self._qd[i], self._last_tau[i] = e._q, e._qd, e._last_tau
        return (
            np.array([s[1] for s in steps]),
            np.array([s[2] for s in steps], dtype=np.bool_),
            stack_infos([s[4] for s in steps]),
        )

    def _observations(self) -> np.ndarray:
        """:meth:`TorqueArmReachEnv._get_obs` for every sub-environment (the same operations)."""
        env = self.single_env
        n, k, N = self._n, env.n_obstacles, self.num_envs
        rows, _, p = self._clearances(slice(None))
        obs = np.empty((N, 3 * n + 4 + 4 * k), dtype=np.float32)
        obs[:, :n] = np.cos(self._q)
        obs[:, n : 2 * n] = np.sin(self._q)
        obs[:, 2 * n : 3 * n] = self._qd / env.design.speed
        obs[:, 3 * n : 3 * n + 2] = self._target
        obs[:, 3 * n + 2 : 3 * n + 4] = p - self._target
        per = obs[:, 3 * n + 4 :].reshape(N, k, 4)
        per[:, :, :2] = self._centers - p[:, None, :]
        per[:, :, 2] = self._radii
        per[:, :, 3] = rows.min(axis=1)
        return obs
