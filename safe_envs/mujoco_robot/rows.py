r"""The barrier rows of a MuJoCo robot: high-order CBFs on the cover, joint limits and speeds.

For a cover point ``p`` (radius ``rho``, chord half-length ``s``) and a keep-out sphere
``(C, R)`` (radius with the clearance), ``c = |p - C| - sqrt((R + rho)^2 + s^2)``; for a
plane ``(nu, o)``, ``c = nu . p - o - rho``. Under torque ``c`` has relative degree two, and
the row is the high-order barrier ``psi = dc/dt + k c`` (TorqueArmReach's construction),
with MuJoCo's ``p``, ``J = dp/dq`` (``mj_jac``) and ``Jdot qd`` (``mj_jacDot``)::

    p' = J qd,   p''_0 = J a(x) + Jdot qd,   nu = (p - C) / d,  d = |p - C|,
    psi = nu . p' + k c,
    L_f psi = (|p'|^2 - (nu . p')^2) / d + nu . p''_0 + k nu . p',   L_g psi = nu^T J G(q),

(a plane: no curvature term, ``nu`` its normal). The joint limits give ``+-qd_i + k (q_i -
lo_i)`` and ``k (hi_i - q_i)``-rows, the speeds ``V_i -+ qd_i`` (relative degree one). The
rate bound ``M`` of each row (the filter's sampled-data margin ``M dt / 2``) bounds
``d psi' / ds`` over a period with the design's levers and bounds (speeds up to ``|qd_i| +
A_i dt``): for a sphere ``|c'''| + k |c''|`` with ``|d'''| <= |p'''| + 3 |p'| |p''| / d + 3
|p'|^3 / d^2`` and ``|d''| <= |p''| + |p'|^2 / d`` at ``d >= max(d_0 - |p'| dt, R')``; plus
the integrator's ``2 h Q / dt`` (:mod:`~safe_envs.mujoco_robot.design`).

The gradients (for the generic composition and ``wrappers.certify``) need ``d(J qd)/dq``:
``mj_jacDot`` at unit velocities (:meth:`MujocoDynamics.point_jacobian_partials`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safe_envs.mujoco_robot.cover import KeepOut
from safe_envs.mujoco_robot.design import MujocoArmDesign
from safe_envs.spec import Array

#: a cover point with a lever at most this (m) does not move: no row (its clearance is fixed,
#: checked where the spec is built)
FIXED_LEVER = 1e-9

__all__ = [
    "FIXED_LEVER",
    "RowLayout",
    "cover_clearances",
    "row_layout",
    "row_terms",
    "row_values_grads",
]


@dataclass(frozen=True)
class RowLayout:
    """Which point and which sphere or plane each cover row reads.

    Attributes:
        point: the cover point of each row, ``(R,)``.
        centre: its sphere's centre (zeros for a plane), ``(R, 3)``.
        radius: ``sqrt((R + rho)^2 + s^2)`` for a sphere, ``rho`` for a plane, ``(R,)``.
        normal: a plane's normal (zeros for a sphere), ``(R, 3)``.
        offset: a plane's ``o``, ``(R,)``.
        plane: whether the row is a plane's, ``(R,)``.
        names: one per row.
        limited: the joints with angle limits (their indices).
    """

    point: Array
    centre: Array
    radius: Array
    normal: Array
    offset: Array
    plane: Array
    names: tuple[str, ...]
    limited: Array

    @property
    def cover_rows(self) -> int:
        """How many rows read the cover."""
        return int(self.point.shape[0])


def row_layout(d: MujocoArmDesign, keep_out: list[KeepOut]) -> RowLayout:
    """Every (point, sphere) and (point, plane) pair, then the joint and speed rows' indices."""
    pts = d.points
    point, centre, radius, normal, offset, plane, names = [], [], [], [], [], [], []
    moving = [i for i in range(pts.count) if d.levers[i] > FIXED_LEVER]
    for ko in keep_out:
        for i in moving:
            if ko.is_plane and _level(d, i, ko.normal):
                continue  # its height over the plane never changes: no row (checked at reset)
            if ko.is_plane:
                point.append(i)
                centre.append(np.zeros(3))
                radius.append(pts.rho[i])
                normal.append(ko.normal)
                offset.append(ko.offset)
                plane.append(True)
                names.append(f"{ko.name}:p{i}")
                continue
            for c in range(len(ko.radii)):
                point.append(i)
                centre.append(ko.centres[c])
                radius.append(float(np.hypot(ko.radii[c] + pts.rho[i], pts.half[i])))
                normal.append(np.zeros(3))
                offset.append(0.0)
                plane.append(False)
                names.append(f"{ko.name}[{c}]:p{i}")
    limited = np.flatnonzero(np.isfinite(d.joint_low) & np.isfinite(d.joint_high))
    for j in limited:
        names += [f"joint{j}_low", f"joint{j}_high"]
    for j in range(d.n):
        names += [f"speed{j}_up", f"speed{j}_down"]
    return RowLayout(
        np.array(point, dtype=np.int64), np.array(centre).reshape(-1, 3), np.array(radius),
        np.array(normal).reshape(-1, 3), np.array(offset), np.array(plane, dtype=bool),
        tuple(names), limited,
    )  # fmt: skip


def _level(d: MujocoArmDesign, point: int, normal: Array) -> bool:
    """Whether point ``point`` moves only by world-fixed hinges about ``normal``.

    Only the root joint's axis is fixed in the world; a chain of that one joint about the
    plane's normal keeps the point's height over the plane (its row would be constant,
    with ``L_g psi = 0`` everywhere).
    """
    chain = d.chains[point] if d.chains else ()
    if len(chain) != 1:
        return False
    axis = d.dynamics.model.jnt_axis[chain[0]]
    body = d.dynamics.model.jnt_bodyid[chain[0]]
    dyn = d.dynamics
    world_axis = dyn.data.xmat[body].reshape(3, 3) @ axis  # (the root body's frame is fixed)
    return bool(np.linalg.norm(np.cross(world_axis, normal)) < 1e-9)


def _kinematics(d: MujocoArmDesign, x: Array, partials: bool) -> tuple[Array, ...]:
    """``(a, G, p, J, Jdot qd[, dJ/dq])`` for every cover point at ``x``."""
    dyn = d.dynamics
    dyn.set_state(x)
    a, G = dyn.drift_accel(), dyn.input_accel()
    P = d.points.count
    p, jac, jd = np.zeros((P, 3)), np.zeros((P, 3, d.n)), np.zeros((P, 3))
    dj = np.zeros((P, d.n, 3, d.n)) if partials else None
    for i in range(P):
        body, local = int(d.points.body[i]), d.points.local[i]
        p[i], jac[i], jd[i] = dyn.point_terms(body, local)
        if partials:
            dj[i] = dyn.point_jacobian_partials(body, local)  # type: ignore[index]
    return (a, G, p, jac, jd) + ((dj,) if partials else ())


def _cover_rows(d: MujocoArmDesign, lay: RowLayout, x: Array, partials: bool) -> dict[str, Array]:
    n, k = d.n, d.gain
    qd = x[n:]
    a, G, p, jac, jd, *rest = _kinematics(d, x, partials)
    idx = lay.point
    pr, jr = p[idx], jac[idx]
    pdot = np.einsum("rij,j->ri", jr, qd)
    pdd = np.einsum("rij,j->ri", jr, a) + jd[idx]
    delta = pr - lay.centre
    dist = np.linalg.norm(delta, axis=1)
    safe_dist = np.where(lay.plane, 1.0, np.maximum(dist, 1e-300))
    nu = np.where(lay.plane[:, None], lay.normal, delta / safe_dist[:, None])
    c = np.where(lay.plane, np.einsum("ri,ri->r", nu, pr) - lay.offset - lay.radius,
                 dist - lay.radius)  # fmt: skip
    cdot = np.einsum("ri,ri->r", nu, pdot)
    curv = np.where(lay.plane, 0.0, (np.einsum("ri,ri->r", pdot, pdot) - cdot**2) / safe_dist)
    out = {
        "values": cdot + k * c,
        "drift": curv + np.einsum("ri,ri->r", nu, pdd) + k * cdot,
        "input": np.einsum("ri,rij,jm->rm", nu, jr, G),
        "c": c, "dist": dist,
    }  # fmt: skip
    if partials:
        dj = rest[0][idx]  # (R, n, 3, n): dJ/dq_k
        dpdot_dq = np.einsum("rkij,j->rik", dj, qd)  # d(J qd)/dq_k as columns
        grad_c = np.einsum("ri,rij->rj", nu, jr)
        # d nu/dq_k = (J_k - nu (nu . J_k)) / d (spheres); zero for planes
        proj = jr - nu[:, :, None] * grad_c[:, None, :]
        dnu = np.where(lay.plane[:, None, None], 0.0, proj / safe_dist[:, None, None])
        dcdot_dq = np.einsum("rik,ri->rk", dnu, pdot) + np.einsum("ri,rik->rk", nu, dpdot_dq)
        out["grads"] = np.concatenate([dcdot_dq + k * grad_c, grad_c], axis=1)
        out["grad_c"] = np.concatenate([grad_c, np.zeros_like(grad_c)], axis=1)
    return out


def _rate_bounds(d: MujocoArmDesign, lay: RowLayout, x: Array, dist: Array) -> Array:
    """The rate bound ``M`` of every row (module docstring; integrator term included)."""
    n, k, dt, h = d.n, d.gain, d.dt, d.substep
    qd = x[n:]
    w1 = float(np.sum(np.abs(qd) + d.accel * dt))
    a1, j1 = float(np.sum(d.accel)), float(np.sum(d.jerk))
    damp1 = float(np.sum(d.damping_accel))
    lev = d.levers[lay.point]
    v = lev * w1
    acc = lev * (a1 + w1**2)
    jrk = lev * (j1 + 3 * w1 * a1 + w1**3)
    dl = np.maximum(dist - v * dt, lay.radius)
    curv = np.where(lay.plane, 0.0, 1.0)
    inv = curv / np.maximum(dl, 1e-300)
    m = jrk + 3 * v * acc * inv + 3 * v**3 * inv**2 + k * (acc + v**2 * inv)
    d_q = lev * w1 * a1 * (1 + lev * inv) + k * lev * a1
    third = lev * w1**3 * (1 + 3 * lev * inv + 3 * lev**2 * inv**2)
    second_vv = lev * w1**2 * (1 + lev * inv)
    second_va = lev * w1 * a1 * (1 + lev * inv)
    curvature = third + k * second_vv + 2 * second_va  # |D^2 psi| along (qd, qdd)
    lim = lay.limited
    if d.integrator == "rk4":
        q = 1.5 * curvature
        joint_q, speed_q = np.zeros(lim.size), np.zeros(n)
    else:
        q = d_q + lev * damp1 + 0.5 * curvature
        joint_q = k * d.accel[lim] + d.damping_accel[lim]
        speed_q = d.damping_accel
    cover = m + 2 * h * q / dt
    joint = d.jerk[lim] + k * d.accel[lim] + 2 * h * joint_q / dt
    speed = d.jerk + 2 * h * speed_q / dt
    return np.concatenate([cover, np.repeat(joint, 2), np.repeat(speed, 2)])


def _joint_rows(d: MujocoArmDesign, lay: RowLayout, x: Array, a: Array, G: Array) -> tuple:
    """Values, drifts and inputs of the angle-limit rows, then the speed rows."""
    n, k = d.n, d.gain
    q, qd = x[:n], x[n:]
    lim = lay.limited
    lo, hi = d.joint_low[lim], d.joint_high[lim]
    vals = np.stack([qd[lim] + k * (q[lim] - lo), -qd[lim] + k * (hi - q[lim])], 1).ravel()
    drift = np.stack([a[lim] + k * qd[lim], -a[lim] - k * qd[lim]], 1).ravel()
    inp = np.stack([G[lim], -G[lim]], 1).reshape(-1, G.shape[1])
    V = d.speed_limit
    svals = np.stack([V - qd, V + qd], 1).ravel()
    sdrift = np.stack([-a, a], 1).ravel()
    sinp = np.stack([-G, G], 1).reshape(-1, G.shape[1])
    return np.concatenate([vals, svals]), np.concatenate([drift, sdrift]), np.vstack([inp, sinp])


def row_terms(d: MujocoArmDesign, lay: RowLayout, x: Array) -> tuple[Array, ...]:
    """``(values, L_f, L_g, worst, rate)`` of every row at ``x`` (no disturbance: zeros)."""
    x = np.asarray(x, dtype=np.float64)
    cover = _cover_rows(d, lay, x, partials=False)
    a, G = d.dynamics.drift_accel(), d.dynamics.input_accel()
    jv, jf, jg = _joint_rows(d, lay, x, a, G)
    values = np.concatenate([cover["values"], jv])
    drift = np.concatenate([cover["drift"], jf])
    inp = np.vstack([cover["input"].reshape(-1, G.shape[1]), jg])
    rate = _rate_bounds(d, lay, x, cover["dist"])
    return values, drift, inp, np.zeros(values.shape[0]), rate


def row_values_grads(
    d: MujocoArmDesign, lay: RowLayout, x: Array
) -> tuple[Array, Array, Array, Array]:
    """Every row's value ``(k,)`` and gradient ``(k, 2 n)``, the cover's ``c`` and theirs."""
    x = np.asarray(x, dtype=np.float64)
    n, k = d.n, d.gain
    cover = _cover_rows(d, lay, x, partials=True)
    a, G = d.dynamics.drift_accel(), d.dynamics.input_accel()
    jv, _, _ = _joint_rows(d, lay, x, a, G)
    grads = [cover["grads"].reshape(-1, 2 * n)]
    eye = np.eye(n)
    for j in lay.limited:
        grads.append(np.concatenate([k * eye[j], eye[j]])[None])
        grads.append(np.concatenate([-k * eye[j], -eye[j]])[None])
    for j in range(n):
        grads.append(np.concatenate([np.zeros(n), -eye[j]])[None])
        grads.append(np.concatenate([np.zeros(n), eye[j]])[None])
    values = np.concatenate([cover["values"], jv])
    return values, np.vstack(grads), cover["c"], cover["grad_c"]


def cover_clearances(d: MujocoArmDesign, lay: RowLayout, x: Array) -> Array:
    """``c`` of every cover row at ``x`` (the positions' constraints of the certified set)."""
    return _cover_rows(d, lay, np.asarray(x, dtype=np.float64), partials=False)["c"]
