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

from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from safe_envs.mujoco_robot.cover import KeepOut
from safe_envs.mujoco_robot.design import BRAKING_TIME, MujocoArmDesign
from safe_envs.mujoco_robot.rows import (
    RowLayout,
    cover_clearances,
    row_layout,
    row_terms,
    row_values_grads,
)
from safe_envs.spec import Array, Barrier, BarrierTerms, SafetySpec

__all__ = ["mujoco_safety_spec"]


#: states whose rows a spec keeps (a finite-difference probe asks every row at each offset)
CACHED_STATES = 64


class _Rows:
    """The rows at the states last asked for (one MuJoCo pass serves every row's callable)."""

    def __init__(self, d: MujocoArmDesign, lay: RowLayout) -> None:
        self.d, self.lay = d, lay
        self._terms: OrderedDict[bytes, tuple[Array, ...]] = OrderedDict()
        self._grads: OrderedDict[bytes, tuple[Array, ...]] = OrderedDict()
        self._clear: OrderedDict[bytes, tuple[Array, ...]] = OrderedDict()

    def _cached(self, cache: OrderedDict, x: Array, compute: Callable) -> tuple[Array, ...]:
        x = np.asarray(x, dtype=np.float64)
        key = x.tobytes()
        hit = cache.get(key)
        if hit is None:
            hit = cache[key] = compute(self.d, self.lay, x)
            if len(cache) > CACHED_STATES:
                cache.popitem(last=False)
        return hit

    def terms(self, x: Array) -> tuple[Array, ...]:
        return self._cached(self._terms, x, row_terms)

    def grads(self, x: Array) -> tuple[Array, ...]:
        return self._cached(self._grads, x, row_values_grads)

    def constraint_values(self, x: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        n = self.d.n
        q, qd = x[:n], x[n:]
        lim = self.lay.limited
        hit = self._grads.get(x.tobytes())
        c = hit[2] if hit is not None else self._cached(self._clear, x, _cover_c)[0]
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


def _cover_c(d: MujocoArmDesign, lay: RowLayout, x: Array) -> tuple[Array]:
    return (cover_clearances(d, lay, x),)


def _batched(fn: Callable[[Array], Any]) -> Callable[[Array], Any]:
    """``fn`` of one state, also over a batch ``(N, n)`` (one state at a time, stacked)."""

    def batched(x: Array) -> Any:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 1:
            return fn(x)
        out = [fn(row) for row in x.reshape(-1, x.shape[-1])]
        if isinstance(out[0], tuple):
            return tuple(np.stack(parts).reshape(x.shape[:-1] + np.shape(parts[0]))
                         for parts in zip(*out, strict=True))  # fmt: skip
        return np.stack(out).reshape(x.shape[:-1] + np.shape(out[0]))

    return batched


def _row(rows: _Rows, j: int, name: str) -> Barrier:
    return Barrier(
        name=name,
        h=_batched(lambda x: float(rows.terms(x)[0][j])),
        grad=_batched(lambda x: rows.grads(x)[1][j].copy()),
        rate_bound=lambda x, dt: _batched(lambda z: float(rows.terms(z)[4][j]))(x),
        description="MuJoCo robot row (cover HOCBF, joint limit or speed)",
    )


def _constraint(rows: _Rows, j: int, name: str) -> Barrier:
    return Barrier(
        name=name,
        h=_batched(lambda x: float(rows.constraint_values(x)[j])),
        grad=_batched(lambda x: rows.constraint_grads(x)[j].copy()),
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

    @_batched
    def f(x: Array) -> Array:
        dyn.set_state(x)
        return np.concatenate([np.asarray(x, dtype=np.float64)[n:], dyn.drift_accel()])

    @_batched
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
        stacked_barriers=_batched(lambda x: rows.grads(x)[:2]), vectorized=True,
        stacked_constraints=rows.constraint_values, fused_terms=fused,
        uncertified=tuple(d.uncertified) + tuple(uncertified),
        state_box=(np.concatenate([lo, -d.speed_limit]), np.concatenate([hi, d.speed_limit])),
    )  # fmt: skip
