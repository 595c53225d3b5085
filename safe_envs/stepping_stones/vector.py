"""The walker's native vector env: every sub-environment stepped at once with numpy.

Resets and impacts run on each sub-environment's own :class:`SteppingStonesEnv` object; the
guard, the LIP's flow, the constraints, rewards and infos are computed for the whole batch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safe_envs.spec import Array, SafetySpec
from safe_envs.stepping_stones.barriers import _constraint_values_and_grads
from safe_envs.stepping_stones.design import lip_flow
from safe_envs.stepping_stones.env import SteppingStonesEnv
from safe_envs.stepping_stones.terrain import _first_contacts
from safe_envs.vector import Group, NativeVectorEnv, stack_infos

__all__ = ["SteppingStonesVectorEnv"]


class SteppingStonesVectorEnv(NativeVectorEnv):
    """``num_envs`` SteppingStones sub-environments stepped at once with numpy.

    ``gym.make_vec("safe_envs/SteppingStones-v0", num_envs=N, **kwargs)`` builds it (the
    default ``vectorization_mode`` for this id). Sub-environment ``i`` is a
    :class:`SteppingStonesEnv` built with ``kwargs`` and reset with seed ``seed + i``
    (:class:`~safe_envs.vector.NativeVectorEnv` seeds, autoresets and masks infos as
    ``SyncVectorEnv`` does): every reset runs :meth:`SteppingStonesEnv.reset` itself on
    that sub-environment's own env object (its terrain, stance and start), every step
    checks the touch-down guard (:func:`~safe_envs.stepping_stones.terrain.first_contact`,
    row by row) and flows the LIP for all sub-environments at once, and the
    sub-environments whose swing foot touches down this period take the impact map
    (:meth:`SteppingStonesEnv._touch_down`: the stance switch, the next stone of their own
    terrain, the trailing foot) on their own env object, then flow for the rest of the
    period; rewards, costs, infos and observations are the single env's, as arrays. A test
    compares whole trajectories with ``SyncVectorEnv`` to 1e-12.

    The spec depends on the walker's design only (the terrain enters through the state's
    ``a, w, sigma_lo, sigma_hi``), so every sub-environment shares one (:attr:`safety`)
    and a shield filters the whole batch in one call; an episode reset with
    ``options={"stones": ...}`` outside the certified region has a spec of its own (its
    reasons), then :meth:`sub_safety` gives each one's.

    Args:
        num_envs: the number of sub-environments.
        max_episode_steps: the time limit (``make_vec`` passes the registration's 600).
        **kwargs: :class:`SteppingStonesEnv`'s arguments (``render_mode`` must be ``None``).
    """

    def __init__(
        self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs: Any
    ) -> None:
        env = self._init_around(SteppingStonesEnv, num_envs, max_episode_steps, kwargs)
        n = self.num_envs
        #: one env object per sub-environment: its terrain, stance stone and impacts (sharing
        #: the single env's spec: ``copy.copy`` would build one per copy)
        self._episodes = [self._share(env) for _ in range(n)]
        self._x = np.zeros((n, 8))
        # each episode's stance stone, stance x, landings and last stone (its env object's,
        # kept as arrays: they change only at resets and impacts)
        self._k = np.zeros(n, dtype=np.int64)
        self._p = np.zeros(n)
        self._landings = np.zeros(n, dtype=np.int64)
        self._last = np.zeros(n, dtype=np.int64)
        self._ids = np.arange(n)
        self._shared: SafetySpec | None = env.safety

    @staticmethod
    def _share(env: SteppingStonesEnv) -> SteppingStonesEnv:
        """A shallow copy of ``env`` (its attributes shared; a reset replaces the episode's)."""
        out = object.__new__(type(env))
        out.__dict__.update(env.__dict__)
        return out

    # ------------------------------------------------------------------ what the shields read
    @property
    def states(self) -> Array:
        """The true states ``(y, v, sx, sz, a, w, sigma_lo, sigma_hi)``, ``(num_envs, 8)``."""
        return self._x.copy()

    @property
    def safety(self) -> SafetySpec | None:
        """The spec every sub-environment shares (``None`` where an episode has its own)."""
        return self._shared

    def sub_safety(self, i: int) -> SafetySpec:
        """Sub-environment ``i``'s spec (its episode's)."""
        return self._episodes[i].safety

    def _sub_env_attributes(self, i: int) -> SteppingStonesEnv:
        return self._episodes[i]

    # ------------------------------------------------------------------ resets and steps
    def _reset_group(self, group: Group, options: dict[str, Any]) -> dict[str, Any]:
        infos = []
        shared = self._shared
        for i in self._ids[group].tolist():
            e = self._episodes[i]
            e._np_random = self.generator(i)
            infos.append(e.reset(options=options or None)[1])
            self._x[i] = e._x
            self._sync_episode(i)
            shared = shared if e._safety is shared else None
        if shared is None:  # some episode has a spec of its own (or had): look at all of them
            self._find_shared()
        return stack_infos(infos)

    def _sync_episode(self, i: int) -> None:
        e = self._episodes[i]
        self._k[i], self._p[i], self._landings[i] = e._k, e._p, e._landings
        self._last[i] = e._n_real - 1

    def _find_shared(self) -> None:
        first = self._episodes[0].safety
        self._shared = first if all(e.safety is first for e in self._episodes) else None

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickled episodes rebuild their specs: those of equal reasons share one again."""
        self.__dict__.update(state)
        first = self._episodes[0]
        for e in self._episodes:
            if e._episode_reasons == first._episode_reasons:
                e._safety = first._safety
        self._find_shared()

    def _step_group(
        self, group: Group, actions: np.ndarray
    ) -> tuple[Array, np.ndarray, dict[str, Any]]:
        env = self.single_env
        d, dt, omega = env.design, env.dt, env.omega
        u = np.asarray(actions, dtype=np.float64)
        ids = self._ids[group]
        finite = np.isfinite(u).all(axis=1)
        if not finite.all():
            bad = np.flatnonzero(~finite)
            raise ValueError(
                f"actions must be finite; sub-environment(s) {ids[bad].tolist()} got "
                f"{u[bad].tolist()}; no state changed"
            )
        clipped = (np.abs(u[:, 0]) > 1.0) | (np.abs(u[:, 1]) > 1.0)
        u = np.clip(u, -1.0, 1.0)
        ux, uz = d.swing_speed * u[:, 0], d.lift_speed * u[:, 1]
        x = self._x[group].copy()  # self._x keeps the states before the step until the end
        y, v, sx, sz = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
        t_hit = _first_contacts(sx, sz, ux, uz, dt)
        y_new, v_new = lip_flow(y, v, omega, dt)
        x[:, 0], x[:, 1] = y_new, v_new
        x[:, 2] = sx + ux * dt
        x[:, 3] = sz + uz * dt
        landed, missed, stumbled = self._touch_downs(ids, x, t_hit, ux)
        self._x[group] = x
        stance, stone = self._p[group].copy(), self._k[group].copy()  # (infos own their arrays)
        taken, last = self._landings[group].copy(), self._last[group]
        cons, _ = _constraint_values_and_grads(d, x)
        lowest = cons[:, 0].copy()
        for j in range(1, cons.shape[1]):  # columns: a reduction along a short axis is slow
            np.minimum(lowest, cons[:, j], out=lowest)
        fell = (cons[:, 2] < 0.0) | (cons[:, 3] < 0.0)
        rel = (x[:, 1] - env.desired_speed) / env.desired_speed
        infos = {
            "cost": (lowest < 0.0).astype(np.float64),
            "constraint_values": cons,
            "min_constraint": lowest,
            "is_success": ~missed & ~fell & (stone >= last),
            "landed": landed,
            "missed_stone": missed,
            "stumbled": stumbled,
            "fell": fell,
            "stance_x": stance,
            "stance_stone": stone,
            "steps_taken": taken,
            "capture_point": x[:, 0] + x[:, 1] / omega,
            "reward_speed": 1.0 - np.minimum(rel * rel, 2.0),
            "reward_ctrl": -env.ctrl_cost_weight * (u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1]),
            "action_clipped": clipped,
            "swing_velocity": np.stack([d.swing_speed * u[:, 0], d.lift_speed * u[:, 1]], axis=1),
        }
        reward = infos["reward_speed"] + infos["reward_ctrl"]
        return reward, (lowest < 0.0) | infos["is_success"], infos

    def _touch_downs(
        self, ids: Array, x: Array, t_hit: Array, ux: Array
    ) -> tuple[Array, Array, Array]:
        """The impacts of a step: rows ``r`` of ``x`` whose foot touched down at ``t_hit[r]``.

        Each runs the impact map on its sub-environment's own object (``ids[r]``: its terrain
        and stance), from the state before the step (``self._x``), then flows for the rest of
        the period into ``x[r]``. Returns the rows' ``landed``, ``missed`` and ``stumbled``.
        """
        env = self.single_env
        dt, omega = env.dt, env.omega
        landed = np.zeros(ids.shape[0], dtype=np.bool_)
        missed, stumbled = landed.copy(), landed.copy()
        for r in np.flatnonzero(~np.isnan(t_hit)).tolist():
            i = int(ids[r])
            e = self._episodes[i]
            old = self._x[i]
            t = float(t_hit[r])
            y1, v1 = lip_flow(old[0], old[1], omega, t)
            events: dict[str, Any] = {}
            e._x = old.copy()  # (the impact map reads the stance's terrain coordinates)
            e._touch_down(float(y1), float(v1), float(old[2] + float(ux[r]) * t), events)
            e._x[0], e._x[1] = lip_flow(e._x[0], e._x[1], omega, dt - t)
            x[r] = e._x
            self._sync_episode(i)
            landed[r], missed[r], stumbled[r] = True, events["missed"], events["stumbled"]
        return landed, missed, stumbled

    def _observations(self) -> np.ndarray:
        """:meth:`SteppingStonesEnv._get_obs` for every sub-environment."""
        x = self._x
        obs = np.empty((self.num_envs, 9), dtype=np.float32)
        obs[:, :2] = x[:, :2]
        obs[:, 2] = x[:, 0] + x[:, 1] / self.single_env.omega
        obs[:, 3:6] = x[:, 2:5]
        obs[:, 6] = x[:, 4] + x[:, 5]
        obs[:, 7:] = x[:, 6:]
        return obs
