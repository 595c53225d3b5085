"""ArmReach's native vector env: every sub-environment's joints integrated at once with numpy.

Resets run :meth:`ArmReachEnv.reset` on each sub-environment's own env object;
:meth:`ArmReachVectorEnv.batched_safety` gives one spec over the states extended by
each episode's layout, so a shield filters the whole batch in one call.
"""

from __future__ import annotations

import copy
import functools
from typing import Any

import numpy as np

from safe_envs.arm_reach.barriers import fused_terms_with, rate_bound_at
from safe_envs.arm_reach.env import ArmReachEnv
from safe_envs.arms.kinematics import forward_kinematics, jacobian
from safe_envs.spec import Array, Barrier, BarrierTerms, Disturbance, SafetySpec
from safe_envs.vector import Group, NativeVectorEnv, stack_infos

__all__ = ["ArmReachVectorEnv"]

#: groups of at most this many sub-environments step through the single env's own step
_SCALAR_MAX = 8


class ArmReachVectorEnv(NativeVectorEnv):
    """``num_envs`` ArmReach sub-environments stepped at once with numpy.

    ``gym.make_vec("safe_envs/ArmReach-v0", num_envs=N, **kwargs)`` builds it (the
    default ``vectorization_mode`` for this id). Sub-environment ``i`` is an
    :class:`ArmReachEnv` built with ``kwargs`` and reset with seed ``seed + i``
    (:class:`~safe_envs.vector.NativeVectorEnv` seeds, autoresets and masks infos
    as ``SyncVectorEnv`` does): every reset runs :meth:`ArmReachEnv.reset` itself
    on that sub-environment's own env object (its layout sampling, certification
    and spec), and every step integrates all joints at once (``q + dt (s u + w)``,
    wrapped; uniform and extreme noise drawn from each sub-environment's own
    generator), with the single env's rewards, costs, infos and observations as
    arrays. A test compares whole trajectories with ``SyncVectorEnv`` to 1e-12.
    With ``collision="links"`` or ``noise_mode="adversarial"``, and for groups of
    at most 8 sub-environments, the sub-environments step one by one through
    :meth:`ArmReachEnv.step` (the segment clearances and the adversary are per
    layout).

    Each episode has its own layout, so its own spec (:meth:`sub_safety`; the
    shared :attr:`safety` is ``None``); :meth:`batched_safety` gives one spec over
    states extended by the layout, ``(q, c_1, .., c_k, r_1 + delta, .., r_k + delta)``,
    whose barrier rows are every sub-environment's own, so a shield filters the
    whole batch in one call (end-effector collision).

    Args:
        num_envs: the number of sub-environments.
        max_episode_steps: the time limit (``make_vec`` passes the registration's 200).
        **kwargs: :class:`ArmReachEnv`'s arguments (``render_mode`` must be ``None``).
    """

    def __init__(
        self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs: Any
    ) -> None:
        env = self._init_around(ArmReachEnv, num_envs, max_episode_steps, kwargs)
        n, k = env.n_links, env.n_obstacles
        #: one env object per sub-environment: its episode's layout, spec and resets
        self._episodes = [copy.copy(env) for _ in range(self.num_envs)]
        self._q = np.tile(env._home, (self.num_envs, 1))
        self._target = np.zeros((self.num_envs, 2))
        self._centers = np.zeros((self.num_envs, k, 2))
        self._radii = np.zeros((self.num_envs, k))
        self._safe = np.zeros((self.num_envs, k))
        self._ids = np.arange(self.num_envs)
        self._one_by_one = env._links or env.noise_mode == "adversarial"
        self._layout_spec: SafetySpec | None = None
        self._n, self._k = n, k

    # ------------------------------------------------------------------ what the shields read
    @property
    def states(self) -> Array:
        """The joint angles ``q``, shape ``(num_envs, n_links)`` (a copy)."""
        return self._q.copy()

    @property
    def safety(self) -> None:
        """``None``: every episode has a layout (and a spec) of its own (:meth:`sub_safety`)."""
        return None

    def sub_safety(self, i: int) -> SafetySpec:
        """Sub-environment ``i``'s episode spec (the single env's, for its layout)."""
        return self._episodes[i].safety

    def batched_safety(self) -> tuple[SafetySpec, Array] | None:
        """One spec over ``(q, layout)`` for every sub-environment, and those states.

        The state ``(q, c_1x, c_1y, .., c_kx, c_ky, R_1, .., R_k)`` (``R_j = r_j + delta``)
        with ``f = 0``, ``g = (max_joint_speed I; 0)`` and the joint-speed noise entering
        ``q`` only: for every sub-environment the barrier values, rows and right-hand
        sides are those of its own episode spec (the layout does not move), so one
        ``filter_batch`` call filters all of them. ``None`` with ``collision="links"``.
        """
        if self.single_env._links:
            return None
        if self._layout_spec is None:
            self._layout_spec = self._build_layout_spec()
        n, k = self._n, self._k
        x = np.empty((self.num_envs, n + 3 * k))
        x[:, :n] = self._q
        x[:, n : n + 2 * k] = self._centers.reshape(self.num_envs, 2 * k)
        x[:, n + 2 * k :] = self._safe
        return self._layout_spec, x

    def _sub_env_attributes(self, i: int) -> ArmReachEnv:
        return self._episodes[i]

    # ------------------------------------------------------------------ resets and steps
    def _reset_group(self, group: Group, options: dict[str, Any]) -> dict[str, Any]:
        infos = []
        for i in self._ids[group].tolist():
            e = self._episodes[i]
            e._np_random = self.generator(i)
            infos.append(e.reset(options=options or None)[1])
            self._q[i] = e._q
            self._target[i] = e._target_xy
            self._centers[i] = e._centers
            self._radii[i] = e._radii
            self._safe[i] = e._safe_radii
        return stack_infos(infos)

    def _step_group(
        self, group: Group, actions: np.ndarray
    ) -> tuple[Array, np.ndarray, dict[str, Any]]:
        env = self.single_env
        u = np.asarray(actions, dtype=np.float64)
        finite = np.isfinite(u @ np.ones(self._n))
        if not finite.all():
            bad = np.flatnonzero(~finite)
            raise ValueError(
                f"actions must be finite; sub-environment(s) {self._ids[group][bad].tolist()} got "
                f"{u[bad].tolist()}; no state changed"
            )
        ids = self._ids[group]
        if self._one_by_one or ids.shape[0] <= _SCALAR_MAX:
            return self._step_one_by_one(ids, u)
        clipped = np.zeros(ids.shape[0], dtype=np.bool_)
        for c in range(self._n):  # columns: a reduction along a short axis is slow
            clipped |= (u[:, c] < -1.0) | (u[:, c] > 1.0)
        if clipped.any():
            u = np.clip(u, -1.0, 1.0)
        qdot = env.max_joint_speed * u + self._noise(ids)
        q = env._wrap(self._q[group] + env.dt * qdot)
        if env.joint_speed_noise == 0.0:  # held still (the backup): the pose is kept to the bit
            still = ~np.any(qdot, axis=1)
            if still.any():
                q[still] = self._q[group][still]
        self._q[group] = q
        p = forward_kinematics(q, env.design.lengths)
        target, centers = self._target[group], self._centers[group]
        radii, safe = self._radii[group], self._safe[group]
        diff = p[:, None, :] - centers
        dist_sq = np.einsum("nkd,nkd->nk", diff, diff)
        values = dist_sq - safe**2  # h_j, eq. 68
        lowest = values[:, 0].copy()
        collision = dist_sq[:, 0] < radii[:, 0] ** 2
        for j in range(1, self._k):
            np.minimum(lowest, values[:, j], out=lowest)
            collision |= dist_sq[:, j] < radii[:, j] ** 2
        dist = np.hypot(p[:, 0] - target[:, 0], p[:, 1] - target[:, 1])
        effort = u[:, 0] * u[:, 0]
        for c in range(1, self._n):
            effort += u[:, c] * u[:, c]
        infos = {
            "cost": (lowest < 0.0).astype(np.float64),
            "constraint_values": values,
            "min_constraint": lowest,
            "collision": collision,
            "distance": dist,
            "is_success": dist <= env.success_tolerance,
            "reward_dist": -dist,
            "reward_ctrl": -env.ctrl_cost_weight * effort,
            "action_clipped": clipped,
            "end_effector": p,
        }
        reward = infos["reward_dist"] + infos["reward_ctrl"]
        terminated = (
            lowest < 0.0 if env.terminate_on_violation else np.zeros(ids.shape[0], dtype=np.bool_)
        )
        return reward, terminated, infos

    def _noise(self, ids: np.ndarray) -> Array | float:
        """Each sub-environment's joint-speed noise, drawn as :meth:`ArmReachEnv._sample_noise`."""
        env = self.single_env
        b = env.joint_speed_noise
        if b == 0.0:
            return 0.0
        out = np.empty((ids.shape[0], self._n))
        for p, i in enumerate(ids.tolist()):
            rng = self.generator(i)
            if env.noise_mode == "uniform":
                out[p] = rng.uniform(-b, b, size=self._n)
            else:  # extreme
                out[p] = b * rng.choice([-1.0, 1.0], size=self._n)
        return out

    def _step_one_by_one(self, ids: np.ndarray, u: Array) -> tuple[Array, np.ndarray, dict]:
        """:meth:`ArmReachEnv.step` itself, on each sub-environment's env object."""
        steps = []
        for p, i in enumerate(ids.tolist()):
            e = self._episodes[i]
            e._q = self._q[i].copy()
            e._trail = [forward_kinematics(e._q, e.design.lengths)]
            steps.append(e.step(u[p]))
            self._q[i] = e._q
        return (
            np.array([s[1] for s in steps]),
            np.array([s[2] for s in steps], dtype=np.bool_),
            stack_infos([s[4] for s in steps]),
        )

    def _observations(self) -> np.ndarray:
        """:meth:`ArmReachEnv._get_obs` for every sub-environment (the same operations)."""
        env = self.single_env
        if env._links:
            return np.stack([self._observe_one(i) for i in range(self.num_envs)])
        n, k = self._n, self._k
        q = self._q
        p = forward_kinematics(q, env.design.lengths)
        rel = self._centers - p[:, None, :]
        clear = np.sqrt(np.einsum("nkd,nkd->nk", rel, rel)) - self._safe
        obs = np.empty((self.num_envs, 2 * n + 4 + 4 * k), dtype=np.float32)
        obs[:, :n] = np.cos(q)
        obs[:, n : 2 * n] = np.sin(q)
        obs[:, 2 * n : 2 * n + 2] = self._target
        obs[:, 2 * n + 2 : 2 * n + 4] = p - self._target
        per_obstacle = obs[:, 2 * n + 4 :].reshape(self.num_envs, k, 4)
        per_obstacle[:, :, :2] = rel
        per_obstacle[:, :, 2] = self._radii
        per_obstacle[:, :, 3] = clear
        return obs

    def _observe_one(self, i: int) -> np.ndarray:
        e = self._episodes[i]
        e._q = self._q[i].copy()
        e._trail = [forward_kinematics(e._q, e.design.lengths)]
        return e._get_obs()

    # ------------------------------------------------------------------ the layout spec
    def _build_layout_spec(self) -> SafetySpec:
        """:meth:`batched_safety`'s spec (built once: the layout is part of its state)."""
        env = self.single_env
        n, k = self._n, self._k
        noise = env.joint_speed_noise
        barriers = tuple(
            Barrier(
                name=f"obstacle_{j}",
                h=functools.partial(self._layout_value, j),
                grad=functools.partial(self._layout_grad, j),
                rate_bound=functools.partial(self._layout_rate, j),
                description=f"||p(q) - c_{j}||^2 - R_{j}^2, (c_{j}, R_{j}) from the state (eq. 68)",
            )
            for j in range(k)
        )
        return SafetySpec(
            f=self._layout_drift,
            g=self._layout_input_matrix,
            dt=env.dt,
            action_low=-np.ones(n),
            action_high=np.ones(n),
            constraints=barriers,
            barriers=barriers,
            backup=self._layout_backup,
            disturbance=Disturbance(
                matrix=np.vstack([np.eye(n), np.zeros((3 * k, n))]),
                low=np.full(n, -noise),
                high=np.full(n, noise),
                names=tuple(f"joint_speed_noise_{i}" for i in range(n)),
                units="rad/s",
            )
            if noise > 0
            else None,
            alpha=0.5 / env.dt,
            probe_state=self._layout_probe(),
            state_names=tuple(f"q{i}" for i in range(n))
            + tuple(f"c{j}{axis}" for j in range(k) for axis in "xy")
            + tuple(f"R{j}" for j in range(k)),
            action_names=tuple(f"qdot{i}/max_joint_speed" for i in range(n)),
            units="state: rad, m, m; action: fraction of max_joint_speed; h: m^2",
            vectorized=True,
            stacked_barriers=self._layout_stacked,
            fused_terms=self._layout_fused_terms,
        )

    def _layout_probe(self) -> Array:
        """A state of the layout spec: sub-environment 0's pose and layout."""
        k = self._k
        return np.concatenate([self._q[0], self._centers[0].reshape(2 * k), self._safe[0]])

    def _split(self, x: Array) -> tuple[Array, Array, Array]:
        n, k = self._n, self._k
        x = np.asarray(x, dtype=np.float64)
        q = x[..., :n]
        centres = x[..., n : n + 2 * k].reshape(x.shape[:-1] + (k, 2))
        return q, centres, x[..., n + 2 * k :]

    def _layout_stacked(self, x: Array) -> tuple[Array, Array]:
        """The end-effector barriers and their gradients with the layout read from the state."""
        env = self.single_env
        n, k = self._n, self._k
        q, centres, safe = self._split(x)
        p = forward_kinematics(q, env.design.lengths)
        jac = jacobian(q, env.design.lengths)
        diff = p[..., None, :] - centres
        values = np.einsum("...kd,...kd->...k", diff, diff) - safe**2
        grads = np.zeros(x.shape[:-1] + (k, n + 3 * k))
        grads[..., :n] = 2.0 * np.einsum("...kd,...dn->...kn", diff, jac)
        for j in range(k):
            grads[..., j, n + 2 * j : n + 2 * j + 2] = -2.0 * diff[..., j, :]
            grads[..., j, n + 2 * k + j] = -2.0 * safe[..., j]
        return values, grads

    def _layout_value(self, j: int, x: Array) -> Array:
        return self._layout_stacked(x)[0][..., j]

    def _layout_grad(self, j: int, x: Array) -> Array:
        return self._layout_stacked(x)[1][..., j, :]

    def _layout_rate(self, j: int, x: Array, dt: float) -> Array:
        """The single env's rate bound with ``c_j`` from the state."""
        design = self.single_env.design
        q, centres, _ = self._split(x)
        p = forward_kinematics(q, design.lengths)
        return rate_bound_at(design, np.linalg.norm(p - centres[..., j, :], axis=-1), dt)

    def _layout_drift(self, x: Array) -> Array:
        return np.zeros(np.shape(x))

    def _layout_input_matrix(self, x: Array) -> Array:
        n = self._n
        out = np.zeros(np.shape(x)[:-1] + (n + 3 * self._k, n))
        out[..., :n, :] = self.single_env.design.input_eye
        return out

    def _layout_backup(self, x: Array) -> Array:
        """The single env's backup (zero joint speed, or against the nearest obstacle)."""
        env = self.single_env
        n = self._n
        if env.joint_speed_noise == 0.0:
            return np.zeros(np.shape(x)[:-1] + (n,))
        values, grads = self._layout_stacked(x)
        j = np.argmin(values, axis=-1)
        g = np.take_along_axis(grads[..., :n], j[..., None, None], axis=-2)[..., 0, :]
        return np.where(g >= 0.0, 1.0, -1.0)

    def _layout_fused_terms(self, x: Array) -> BarrierTerms:
        """The single env's compiled terms with the layout read from the state."""
        env = self._episodes[0]
        n, k = self._n, self._k
        flat = np.asarray(x, dtype=np.float64).tolist()
        centres, safe = flat[n : n + 2 * k], flat[n + 2 * k :]
        terms = [(centres[2 * j], centres[2 * j + 1], safe[j] * safe[j]) for j in range(k)]
        return fused_terms_with(env.design, np.asarray(flat[:n]), np.array(terms).reshape(k, 3))
