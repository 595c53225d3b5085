"""A :class:`~safe_envs.spec.SafetySpec` for a MuJoCo robot, every term from the engine.

``mujoco_safety_spec(design, keep_out)`` assembles the spec of one layout of keep-out
geoms from a :class:`~safe_envs.mujoco_robot.design.MujocoArmDesign` (derived once per
robot configuration):

* the model ``xdot = (qd, a(x) + G(q) u)`` from MuJoCo (:mod:`~safe_envs.mujoco_robot.model`);
* the barriers: the cover's high-order rows, the joint-limit rows and the speed rows
  (:mod:`~safe_envs.mujoco_robot.rows`), with the ``stacked_barriers`` and ``fused_terms``
  fast paths (one MuJoCo pass per state for every row);
* the constraints: the cover's clearances ``c >= 0`` (they imply MuJoCo's own distance from
  every collision geom to every keep-out is at least the clearance: the cover argument of
  :mod:`~safe_envs.mujoco_robot.cover`), the joint limits and the speed limits. The envs
  charge the judge's distance (``mj_geomDistance``), which these imply;
* the backup: braking ``qdd = -sat(qd / 0.1 s, b)`` as a torque ``M qdd + bias``, in the
  action box (it holds a resting robot still: ``tau = bias``);
* ``state_box``: the joint ranges (``qpos0 +- pi`` where unlimited) and ``|qd| <= V``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from safe_envs.mujoco_robot.cover import KeepOut
from safe_envs.mujoco_robot.design import BRAKING_TIME, MujocoArmDesign
from safe_envs.mujoco_robot.rows import RowLayout, row_layout, row_terms, row_values_grads
from safe_envs.spec import Array, Barrier, BarrierTerms, SafetySpec

__all__ = ["mujoco_safety_spec"]


class _Rows:
    """The rows at the last state asked for (one MuJoCo pass serves every row's callable)."""

    def __init__(self, d: MujocoArmDesign, lay: RowLayout) -> None:
        self.d, self.lay = d, lay
        self._terms_key: bytes | None = None
        self._grads_key: bytes | None = None
        self._terms: tuple[Array, ...] = ()
        self._grads: tuple[Array, ...] = ()

    def terms(self, x: Array) -> tuple[Array, ...]:
        x = np.asarray(x, dtype=np.float64)
        key = x.tobytes()
        if key != self._terms_key:
            self._terms = row_terms(self.d, self.lay, x)
            self._terms_key = key
        return self._terms

    def grads(self, x: Array) -> tuple[Array, ...]:
        x = np.asarray(x, dtype=np.float64)
        key = x.tobytes()
        if key != self._grads_key:
            self._grads = row_values_grads(self.d, self.lay, x)
            self._grads_key = key
        return self._grads

    def constraint_values(self, x: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        n = self.d.n
        q, qd = x[:n], x[n:]
        lim = self.lay.limited
        c = self.grads(x)[2] if self._grads_key == x.tobytes() else _cover_c(self, x)
        joint = np.stack([q[lim] - self.d.joint_low[lim], self.d.joint_high[lim] - q[lim]], 1)
        V = self.d.speed_limit
        return np.concatenate([c, joint.ravel(), np.stack([V - qd, V + qd], 1).ravel()])

    def constraint_grads(self, x: Array) -> Array:
        n = self.d.n
        eye = np.eye(n)
        rows = [self.grads(x)[3]]
        for j in self.lay.limited:
            rows += [np.concatenate([eye[j], np.zeros(n)])[None],
                     np.concatenate([-eye[j], np.zeros(n)])[None]]  # fmt: skip
        for j in range(n):
            rows += [np.concatenate([np.zeros(n), -eye[j]])[None],
                     np.concatenate([np.zeros(n), eye[j]])[None]]  # fmt: skip
        return np.vstack(rows)


def _cover_c(rows: _Rows, x: Array) -> Array:
    from safe_envs.mujoco_robot.rows import cover_clearances

    return cover_clearances(rows.d, rows.lay, x)


def _row(rows: _Rows, j: int, name: str) -> Barrier:
    return Barrier(
        name=name,
        h=lambda x: float(rows.terms(x)[0][j]),
        grad=lambda x: rows.grads(x)[1][j].copy(),
        rate_bound=lambda x, dt: float(rows.terms(x)[4][j]),
        description="MuJoCo robot row (cover HOCBF, joint limit or speed)",
    )


def _constraint(rows: _Rows, j: int, name: str) -> Barrier:
    return Barrier(
        name=name,
        h=lambda x: float(rows.constraint_values(x)[j]),
        grad=lambda x: rows.constraint_grads(x)[j].copy(),
        description="cover clearance, joint limit or speed limit",
    )


def _backup(d: MujocoArmDesign) -> Callable[[Array], Array]:
    b_inv = np.linalg.inv(d.dynamics.actuators.B)

    def backup(x: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return np.stack([backup(row) for row in x])
        n = d.n
        dyn = d.dynamics
        dyn.set_state(x)
        qdd = -np.clip(x[n:] / BRAKING_TIME, -d.braking, d.braking)
        tau = dyn.joint_inertia() @ qdd + dyn.bias_torque()
        return np.clip(b_inv @ tau, d.action_low, d.action_high)

    return backup


def mujoco_safety_spec(
    d: MujocoArmDesign, keep_out: list[KeepOut], probe_state: Array, uncertified: tuple = ()
) -> SafetySpec:
    """The spec of the layout ``keep_out`` for the design ``d`` (module docstring)."""
    lay = row_layout(d, keep_out)
    rows = _Rows(d, lay)
    n = d.n
    dyn = d.dynamics

    def f(x: Array) -> Array:
        dyn.set_state(x)
        return np.concatenate([np.asarray(x, dtype=np.float64)[n:], dyn.drift_accel()])

    def g(x: Array) -> Array:
        dyn.set_state(x)
        return np.vstack([np.zeros((n, dyn.actuators.B.shape[1])), dyn.input_accel()])

    def fused(x: Array) -> BarrierTerms:
        return BarrierTerms(*rows.terms(x))

    k_cover = lay.cover_rows
    cnames = [f"clear:{name}" for name in lay.names[:k_cover]]
    cnames += [nm.replace("_low", "_above_low").replace("_high", "_below_high")
               for nm in lay.names[k_cover : k_cover + 2 * lay.limited.size]]  # fmt: skip
    cnames += [f"speed{j}_{side}" for j in range(n) for side in ("below", "above")]
    q0 = dyn.model.qpos0[dyn.qpos_adr]
    lo = np.where(np.isfinite(d.joint_low), d.joint_low, q0 - np.pi)
    hi = np.where(np.isfinite(d.joint_high), d.joint_high, q0 + np.pi)
    names = tuple(dyn.model.joint(j).name for j in dyn.joint_ids)
    return SafetySpec(
        f=f, g=g, dt=d.dt, action_low=d.action_low, action_high=d.action_high,
        constraints=tuple(_constraint(rows, j, nm) for j, nm in enumerate(cnames)),
        barriers=tuple(_row(rows, j, nm) for j, nm in enumerate(lay.names)),
        backup=_backup(d), alpha=1.0 / d.dt, probe_state=np.asarray(probe_state, float),
        state_names=tuple(f"q_{nm}" for nm in names) + tuple(f"qd_{nm}" for nm in names),
        action_names=d.dynamics.actuators.names,
        units="rad, rad/s; actions in the actuators' control units",
        stacked_barriers=lambda x: rows.grads(x)[:2],
        stacked_constraints=rows.constraint_values, fused_terms=fused,
        uncertified=tuple(d.uncertified) + tuple(uncertified),
        state_box=(np.concatenate([lo, -d.speed_limit]), np.concatenate([hi, d.speed_limit])),
    )  # fmt: skip
