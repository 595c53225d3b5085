"""AdaptiveCruiseVectorEnv: ``num_envs`` AdaptiveCruise cars stepped at once.

Every sub-environment is an :class:`~safe_envs.cruise.env.AdaptiveCruiseEnv`: small
groups step through the single env's own code, larger ones through one compiled pass
(:func:`_step_cars`) that runs the single env's operations in its order.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numba
import numpy as np

from safe_envs.cruise.barriers import minimum_safe_gaps
from safe_envs.cruise.dynamics import _integrate_egos, _lead_motion
from safe_envs.cruise.env import AdaptiveCruiseEnv
from safe_envs.cruise.lead import (
    _CRUISE,
    _PHASE_NAMES,
    _PROFILE_DRAWS,
    LeadState,
    _uniform,
    lead_commands,
)
from safe_envs.cruise.rewards import (
    _CLIPPED,
    _FORCE,
    _LEAD_ACCEL,
    _REWARD,
    _REWARD_CTRL,
    _TERMINATED,
    _cruise_infos,
    _info_cars,
    _observe_cars,
)
from safe_envs.errors import ConfigurationError, check_reset_options
from safe_envs.spec import Array, SafetySpec
from safe_envs.vector import Group, NativeVectorEnv, stack_infos

__all__ = ["AdaptiveCruiseVectorEnv"]

#: groups of at most this many sub-environments step through the single env's own code
_SCALAR_MAX = 8


@numba.njit(cache=True, nogil=True)
def _step_cars(
    v: Array,
    vl: Array,
    d: Array,
    u: Array,
    lead_cmd: Array,
    consts: Array,
    out: Array,
    flags: Array,
) -> None:
    """One control period of every car, in place: :meth:`AdaptiveCruiseEnv.step` for arrays.

    ``v``, ``vl``, ``d`` (the states, overwritten with the next ones), the finite actions
    ``u`` and the lead profile's commands ``lead_cmd``; ``consts`` is
    ``AdaptiveCruiseVectorEnv._step_consts``. The single env's operations in its order
    (numba, no fast-math, so the same IEEE results): the action clipped to ``[-1, 1]``,
    the lead's acceleration clamped to its limits and its exact motion with the speed cap
    and the stop at the period's end, the ego's RK4 sub-steps and stop
    (:func:`_integrate_egos`; Ames et al. 2014's plant, chapter 9.3.5), and
    :func:`~safe_envs.cruise.rewards.cruise_info`'s quantities (:func:`_info_cars`). ``out``
    rows (``_REWARD`` ...): reward,
    cost, the headway barrier ``h = D - T_h v``, the speed and control rewards, the lead's
    acceleration, the force; ``flags`` rows (``_CLIPPED`` ...): action clipped, collision,
    success, terminated. One pass instead of some forty whole-array numpy operations, each
    of which allocates.
    """
    dt, dt2, a_max, b_max, f_scale, h, substeps, f0, mass, c1, c2, th, vd, w, halts = consts
    cars = v.shape[0]
    force = np.empty(cars)
    for i in range(cars):
        ui = u[i]
        flags[_CLIPPED, i] = not (-1.0 <= ui <= 1.0)
        ui = min(1.0, max(-1.0, ui))
        force[i] = ui * f_scale
        out[_REWARD_CTRL, i] = -w * ui * ui
        out[_FORCE, i] = force[i]
    speed, travelled = _integrate_egos(v, force, h, int(substeps), f0, mass, c1, c2)
    for i in range(cars):
        a_l, vl_new, lead_dist = _lead_motion(vl[i], lead_cmd[i], a_max, b_max, dt, dt2)
        d[i] = d[i] + lead_dist - travelled[i]
        v[i], vl[i] = speed[i], vl_new
        out[_LEAD_ACCEL, i] = a_l
    _info_cars(v, vl, d, th, vd, halts, out, flags)


class AdaptiveCruiseVectorEnv(NativeVectorEnv):
    """``num_envs`` AdaptiveCruise sub-environments stepped at once with numpy.

    ``gym.make_vec("safe_envs/AdaptiveCruise-v0", num_envs=N,
    vectorization_mode="vector_entry_point", **kwargs)`` builds it (the default
    ``vectorization_mode`` for this id). Every sub-environment is an
    :class:`AdaptiveCruiseEnv` built with ``kwargs``: the same dynamics (the
    ego's RK4 and its stop, the lead's exact motion and its caps), lead profiles,
    rewards, costs, infos and resets, computed for all of them at once, and
    sub-environment ``i`` agrees with ``gym.make(id, **kwargs)`` reset with seed
    ``seed + i`` under the same actions (a test compares whole trajectories
    across autoresets). Seeding, autoreset (``NEXT_STEP``), the time limit and
    the infos' masks are :class:`~safe_envs.vector.NativeVectorEnv`'s, as
    ``gym.make_vec(..., vectorization_mode="sync")`` does them.

    ``reset(options={"state": x})`` takes ``x`` of shape ``(3,)`` (every reset
    sub-environment starts there, as ``SyncVectorEnv`` passes the option on) or
    ``(num_envs, 3)`` (row ``i`` for sub-environment ``i``); each row must lie in
    the single env's box. A non-finite action raises ``ValueError`` naming the
    sub-environments and leaves every state unchanged. The spec
    (:attr:`safety`, the single env's) is the same for every sub-environment,
    so a shield filters the whole batch with one spec. No rendering.

    Args:
        num_envs: the number of sub-environments.
        max_episode_steps: the time limit (``make_vec`` passes the registration's 300).
        **kwargs: :class:`AdaptiveCruiseEnv`'s arguments (``render_mode`` must be ``None``).
    """

    def __init__(
        self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs: Any
    ) -> None:
        env = self._init_around(AdaptiveCruiseEnv, num_envs, max_episode_steps, kwargs)
        self._scratch = copy.copy(env)  # steps small groups, one sub-environment at a time
        n = self.num_envs
        self._v = np.full(n, env.desired_speed)
        self._vl = np.full(n, env.lead_speed)
        self._d = np.full(n, 100.0)
        self._t = np.zeros(n)
        self._phase = np.zeros(n, dtype=np.int8)
        self._phase_left = np.zeros(n)
        self._phase_param = np.zeros(n)
        self._period = np.ones(n)
        self._ids = np.arange(n)
        d, p = env._design, env._design.plant
        self._step_consts = np.array([  # _step_cars's constants
            d.dt, d.dt2, p.lead_max_accel, p.lead_max_brake, d.force_scale, d.h, d.substeps,
            p.f0, p.mass, d.c1, d.c2, p.headway, d.desired_speed, d.ctrl_cost_weight,
            float(d.terminate_on_violation),
        ])  # fmt: skip

    # ------------------------------------------------------------------ what the shields read
    @property
    def states(self) -> Array:
        """The true states ``(v, v_lead, D)``, shape ``(num_envs, 3)`` (a new array).

        Column-major (each coordinate contiguous), as the barrier terms' batch kernel reads them.
        """
        return np.array([self._v, self._vl, self._d]).T

    @property
    def safety(self) -> SafetySpec:
        """The :class:`~safe_envs.spec.SafetySpec` of every sub-environment (the single env's)."""
        return self.single_env.safety

    def _sub_env_attributes(self, i: int) -> AdaptiveCruiseEnv:
        return self.single_env  # every sub-environment has its parameters

    # ------------------------------------------------------------------ resets
    def _reset_group(self, group: Group, options: dict[str, Any]) -> dict[str, Any]:
        env = self.single_env
        options = check_reset_options(options, ("state",))
        ids = self._ids[group]
        k = ids.shape[0]
        if k <= _SCALAR_MAX:
            return self._reset_one_by_one(ids, options)
        given = "state" in options
        n_draws = _PROFILE_DRAWS.get(env.lead_profile, 0) + (0 if given else 2)
        draws = self.random_draws(ids, n_draws)  # each sub-environment's own generator
        if given:
            v0, vl0, d0 = self._given_states(options["state"], ids)
            col = 0
        else:  # as AdaptiveCruiseEnv.reset: v_0, then the margin over the minimum gap
            v0 = _uniform(draws[:, 0], 0.6, 1.0) * env.desired_speed
            vl0 = np.full(k, env.lead_speed)
            d0 = minimum_safe_gaps(env._design.plant, v0, vl0) + _uniform(draws[:, 1], 20.0, 80.0)
            col = 2
        self._v[group], self._vl[group], self._d[group] = v0, vl0, d0
        self._t[group] = 0.0
        self._phase[group] = _CRUISE
        self._phase_param[group] = 0.0
        prof = env.lead_profile
        if prof == "sinusoidal":  # as start_lead_profile
            self._phase_param[group] = _uniform(draws[:, col], -math.pi, math.pi)
            self._period[group] = _uniform(draws[:, col + 1], 8.0, 16.0)
        elif prof == "stop_and_go":
            self._phase_left[group] = _uniform(draws[:, col], 3.0, 8.0)
        elif prof == "hard_braking":
            self._phase_left[group] = _uniform(draws[:, col], 2.0, 8.0)
        elif prof == "random":
            self._phase_left[group] = 0.0
        out, flags = np.zeros((7, k)), np.zeros((4, k), dtype=np.bool_)  # no action, no lead
        out[_REWARD_CTRL] = -env.ctrl_cost_weight * 0.0 * 0.0  # as _get_info(0.0, ...): -0.0
        c = self._step_consts
        th, vd, halts = c[11], c[12], c[14]
        _info_cars(self._v[group], self._vl[group], self._d[group], th, vd, halts, out, flags)
        return _cruise_infos(out, flags)

    def _reset_one_by_one(self, ids: np.ndarray, options: dict[str, Any]) -> dict[str, Any]:
        """Reset sub-environments ``ids`` with :meth:`AdaptiveCruiseEnv.reset` itself."""
        rows = None
        if "state" in options:
            v0, vl0, d0 = self._given_states(options["state"], ids)  # checked
            rows = np.stack([v0, vl0, d0], axis=1)
        infos = []
        for p, i in enumerate(ids.tolist()):
            self._load(i)
            opts = {"state": rows[p]} if rows is not None else None
            infos.append(self._scratch.reset(options=opts)[1])
            self._store(i)
        return stack_infos(infos)

    def _load(self, i: int) -> None:
        """Put sub-environment ``i``'s state (and generator) into the scratch single env."""
        e = self._scratch
        e._set_state(float(self._v[i]), float(self._vl[i]), float(self._d[i]))
        e._t = float(self._t[i])
        e._lead = LeadState(
            _PHASE_NAMES[int(self._phase[i])],
            float(self._phase_left[i]),
            float(self._phase_param[i]),
            float(self._period[i]),
        )
        e._np_random = self.generator(i)
        e._started = True

    def _store(self, i: int) -> None:
        """Read the scratch single env's state back into sub-environment ``i``."""
        e = self._scratch
        self._v[i], self._vl[i], self._d[i] = e._xs
        self._t[i] = e._t
        lead = e._lead
        self._phase[i] = _PHASE_NAMES.index(lead.phase)
        self._phase_left[i], self._phase_param[i], self._period[i] = (
            lead.left,
            lead.param,
            lead.period,
        )

    def _given_states(self, state: Any, ids: np.ndarray) -> tuple[Array, Array, Array]:
        """``options["state"]`` as columns for sub-environments ``ids``, each row checked."""
        x = np.asarray(state, dtype=np.float64) if np.ndim(state) == 2 else None
        if x is not None and x.shape != (self.num_envs, 3):
            raise ConfigurationError(
                f"state must have shape (3,) or (num_envs, 3) = ({self.num_envs}, 3), got {x.shape}"
            )
        if x is None:
            rows = np.tile(self.single_env._check_state(state), (ids.shape[0], 1))
        else:
            rows = np.array([self.single_env._check_state(x[i]) for i in ids.tolist()])
        return rows[:, 0].copy(), rows[:, 1].copy(), rows[:, 2].copy()

    # ------------------------------------------------------------------ steps
    def _step_group(
        self, group: Group, actions: np.ndarray
    ) -> tuple[Array, np.ndarray, dict[str, Any]]:
        env = self.single_env
        u = np.asarray(actions, dtype=np.float64).reshape(-1)
        finite = np.isfinite(u)
        if not finite.all():
            bad = np.flatnonzero(~finite)
            raise ValueError(
                f"actions must be finite; sub-environment(s) {self._ids[group][bad].tolist()} got "
                f"{u[bad].tolist()}; no state changed"
            )
        ids = self._ids[group]
        if ids.shape[0] <= _SCALAR_MAX:  # AdaptiveCruiseEnv.step itself, one by one
            steps = []
            for p, i in enumerate(ids.tolist()):
                self._load(i)
                steps.append(self._scratch.step(u[p : p + 1]))
                self._store(i)
            return (
                np.array([s[1] for s in steps]),
                np.array([s[2] for s in steps], dtype=np.bool_),
                stack_infos([s[4] for s in steps]),
            )
        k = ids.shape[0]
        whole = isinstance(group, slice)
        v, vl, d = (self._v, self._vl, self._d) if whole else (self._v[group], self._vl[group],
                                                              self._d[group])  # fmt: skip
        lead_cmd = self._lead(group, vl)
        out, flags = np.empty((7, k)), np.empty((4, k), dtype=np.bool_)
        _step_cars(v, vl, d, np.ascontiguousarray(u), lead_cmd, self._step_consts, out, flags)
        if not whole:
            self._v[group], self._vl[group], self._d[group] = v, vl, d
        self._t[group] += env.dt
        infos = _cruise_infos(out, flags)
        return out[_REWARD], flags[_TERMINATED], infos

    def _lead(self, group: Group, vl: Array) -> Array:
        """The lead profiles' commands for the sub-environments of ``group``."""
        ids = self._ids[group]
        phases = (self._phase[group], self._phase_left[group], self._phase_param[group])
        cmd, new = lead_commands(
            self.single_env._design, phases, self._t[group], self._period[group], vl,
            lambda p: self.generator(int(ids[p])),
        )  # fmt: skip
        if new is not phases:
            self._phase[group], self._phase_left[group], self._phase_param[group] = new
        return cmd

    # ------------------------------------------------------------------ observations
    def _observations(self) -> np.ndarray:
        """:meth:`AdaptiveCruiseEnv._get_obs` for every sub-environment (the same operations)."""
        env = self.single_env
        vd, th = env.desired_speed, env.headway
        gap_scale = th * vd
        if self.num_envs <= _SCALAR_MAX:  # plain floats (the same operations) beat numpy here
            rows = zip(self._v.tolist(), self._vl.tolist(), self._d.tolist(), strict=True)
            return np.array(
                [[v / vd, vl / vd, d / gap_scale, (d - th * v) / gap_scale] for v, vl, d in rows],
                dtype=np.float32,
            )
        obs = np.empty((self.num_envs, 4), dtype=np.float32)
        _observe_cars(self._v, self._vl, self._d, vd, th, obs)
        return obs
