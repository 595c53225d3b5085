"""TorqueArmReach's barrier rows: the spec's barriers, constraints and task CLF.

The rows, for the design ``d`` (:class:`~safe_envs.torque_arm.design.TorqueArmDesign`)
and the episode's obstacles ``o`` (:class:`_Obstacles`): per cover point ``p`` and
obstacle ``j`` the high-order barrier ``psi_pj = dc_pj/dt + k c_pj``, then the speed rows
``V -+ qd`` and the angle-limit HOCBFs of the joints 2..n (the env's docstring, "Safety",
has the argument). Two ways to the same numbers:

- one row at a time: :func:`_stacked_barriers` (values and gradients),
  :func:`_stacked_constraints` and :func:`_rate_bounds` (the sampled-data margins),
  which the spec's per-row callables and the generic composition read;
- every term of every row in one compiled pass, :func:`_barrier_terms_kernel` (the
  filter's hot path), tested against the first to 1e-12. It needs no per-point Jacobian:
  the cover point ``X_p = sum_m l_pm e(theta_m)`` (``l`` the point's levers, ``e(theta) =
  (cos, sin)``) has the Jacobian columns ``dX/dq_a = sum_{m >= a} l_pm perp(e_m)``, so
  with absolute-angle rates ``w = S qd`` and drift accelerations ``wd = S M^-1 (-bias)``::

      X' = G qd = sum_m l_pm w_m perp(e_m),
      X'' = G qdd + d/dt(G) qd = sum_m l_pm (wd_m perp(e_m) - w_m^2 e_m),
      G M^-1 = sum_m l_pm perp(e_m) (S M^-1)_m,

  and for a centre ``C`` at distance ``d`` (unit vector ``nu`` from ``C`` to ``X``)
  ``psi = nu . X' + k c``, ``L_f psi = (|X'|^2 - (nu . X')^2) / d + nu . X'' + k nu .
  X'`` and ``L_g psi = nu^T G M^-1 diag(max_torque)``: the gradient and Hessian action of
  :func:`~safe_envs.arms.kinematics.point_clearance_terms`, contracted. At three links
  and three obstacles the compiled pass is some 15 times faster than the same arithmetic
  in plain Python floats.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numba
import numpy as np

from safe_envs.arms.kinematics import (
    forward_kinematics,
    jacobian,
    point_clearance_terms,
    segment_clearances,
)
from safe_envs.spec import Array, Barrier, BarrierTerms, Disturbance
from safe_envs.torque_arm.design import TorqueArmDesign
from safe_envs.torque_arm.dynamics import _mass_and_bias_kernel
from safe_envs.torque_arm.params import CLF_HORIZON, JERK_CAPS

__all__: list[str] = []


# ---------------------------------------------------------------------- the compiled pass
@numba.njit(cache=True, fastmath=False, nogil=True)
def _barrier_terms_kernel(  # noqa: C901, PLR0912, PLR0915 - one compiled pass (docstring)
    x: Array,
    consts: Array,
    w_pairs: Array,
    levers: Array,
    centers: Array,
    radii: Array,
    jerk_table: Array,
    caps: Array,
    out: Array,
) -> None:
    """Every term of the barrier rows at ``x`` in one compiled pass (the filter's hot path).

    The numbers of :func:`_stacked_barriers`, the spec's ``f``, ``g`` and disturbance and
    :func:`_rate_bounds` (the module docstring has the math; tested against the generic
    composition of the per-row callables to 1e-12), written into ``out`` (nothing to box
    on return: the filter calls this once per step). One pass by design: the mass
    matrix's inverse, the jerk bound and the per-link sums are computed once and shared
    by every row, in registers and small local arrays; split into compiled helpers they
    would return arrays (allocations on the hot path) or recompute what the rows share.
    The arguments are laid out by :func:`_kernel_args`:

    Args:
        x: the state ``(q, qd)``, ``2 n``.
        consts: ``n`` each: ``max_torque``, the joint-acceleration bounds ``A``, ``A dt``,
            the speed limits ``V``, the noise's joint-acceleration bound, ``(s max_torque +
            torque_noise) / max_torque`` (``s`` the spec's action box), the gravity
            moments, friction, armature and the diagonal ``W_kk + I_k``; then ``dt``,
            the joint limit, the gain ``k`` and 1 when torque noise is declared (0
            otherwise).
        w_pairs: ``W`` of :class:`~safe_envs.torque_arm.dynamics.ArmDynamics` (``n x n``).
        levers: the cover points' levers ``l_pm`` (``P x n``).
        centers: the obstacles' centres (``K x 2``).
        radii: ``sqrt(R_j^2 + s_i^2)`` per (point, obstacle) pair, point-major (``P K``).
        jerk_table: the sampled joint-jerk bounds per speed cap (``d.jerk_table``).
        caps: :data:`JERK_CAPS`.
        out: ``k (4 + n)`` floats, filled with the layout of
            ``SafetySpec.fused_terms_flat``: the values, drift terms, input terms
            (row-major, ``k x n``), worst cases and rate bounds of the ``k = P K + 4 n -
            2`` rows, that is the ``P K`` point rows, then the speed rows ``V -+ qd`` and
            the angle-limit rows of joints 2..n.
    """
    n = x.shape[0] // 2
    tau = consts[0:n]
    accel = consts[n : 2 * n]
    accel_dt = consts[2 * n : 3 * n]
    vmax = consts[3 * n : 4 * n]
    noise_accel = consts[4 * n : 5 * n]
    push = consts[5 * n : 6 * n]
    moment = consts[6 * n : 7 * n]
    friction = consts[7 * n : 8 * n]
    armature = consts[8 * n : 9 * n]
    diag = consts[9 * n : 10 * n]
    dt = consts[10 * n]
    lim = consts[10 * n + 1]
    k = consts[10 * n + 2]
    noise = consts[10 * n + 3] > 0.0
    q = x[:n]
    qd = x[n:]

    # --- the mass matrix and the bias (eq. 9.2)
    mt, bias = _mass_and_bias_kernel(q, qd, w_pairs, moment, friction, armature, diag)
    # the inverse by Gauss-Jordan elimination (M is symmetric positive definite)
    aug = np.zeros((n, 2 * n))
    for i in range(n):
        for j in range(n):
            aug[i, j] = mt[i, j]
        aug[i, n + i] = 1.0
    for c in range(n):
        scale = 1.0 / aug[c, c]
        for j in range(2 * n):
            aug[c, j] *= scale
        for r in range(n):
            if r != c:
                f = aug[r, c]
                if f != 0.0:
                    for j in range(2 * n):
                        aug[r, j] -= f * aug[c, j]
    minv = aug[:, n:]

    # --- the joint jerk bound for the speeds reachable within the period
    speed = np.empty(n)
    ratio = -np.inf
    for i in range(n):
        speed[i] = abs(qd[i]) + accel_dt[i]
        r = speed[i] / vmax[i]
        if r > ratio:
            ratio = r
    ncap = caps.shape[0]
    idx = np.searchsorted(caps, ratio - 1e-12)
    jerk = np.empty(n)
    if idx < ncap:
        for i in range(n):
            jerk[i] = jerk_table[idx, i]
    else:
        grow = (ratio / caps[ncap - 1]) ** 3.0
        for i in range(n):
            jerk[i] = jerk_table[ncap - 1, i] * grow

    # --- per link: absolute angles, rates and drift accelerations, cumulated
    drift_acc = np.empty(n)  # qdd = M^-1 (-bias)
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += minv[i, j] * bias[j]
        drift_acc[i] = -s
    cs = np.empty(n)
    sn = np.empty(n)
    wv = np.empty(n)
    wdv = np.empty(n)
    w1v = np.empty(n)
    w2v = np.empty(n)
    w3v = np.empty(n)
    gm = np.empty((n, n))  # (S M^-1)_m diag(tau): link m's row
    cum = np.zeros(n)
    t = w = wd = w1 = w2 = w3 = 0.0
    for m in range(n):
        t += q[m]
        w += qd[m]
        wd += drift_acc[m]
        w1 += speed[m]
        w2 += accel[m]
        w3 += jerk[m]
        cs[m] = math.cos(t)
        sn[m] = math.sin(t)
        wv[m] = w
        wdv[m] = wd
        w1v[m] = w1
        w2v[m] = w2
        w3v[m] = w3
        for a in range(n):
            cum[a] += minv[m, a]
            gm[m, a] = cum[a] * tau[a]

    # --- per cover point: position, velocity, acceleration and input columns
    points = levers.shape[0]
    nobs = centers.shape[0]
    rows = points * nobs
    nj = 2 * n + 2 * (n - 1)
    kr = rows + nj
    values = out[0:kr]
    drift = out[kr : 2 * kr]
    inputs = out[2 * kr : (2 + n) * kr].reshape((kr, n))
    worst = out[(2 + n) * kr : (3 + n) * kr]
    rates = out[(3 + n) * kr : (4 + n) * kr]
    worst[:] = 0.0
    gx = np.empty(n)
    gy = np.empty(n)
    nx = np.empty(n)
    ny = np.empty(n)
    for p in range(points):
        px = py = vx = vy = ax = ay = ddx = ddy = w1sq = jm = 0.0
        for a in range(n):
            gx[a] = 0.0
            gy[a] = 0.0
            nx[a] = 0.0
            ny[a] = 0.0
        for m in range(n):
            lev = levers[p, m]
            if lev == 0.0:
                continue
            c, s, wm, wdm = cs[m], sn[m], wv[m], wdv[m]
            ww = wm * wm
            px += lev * c
            py += lev * s
            vx -= lev * s * wm
            vy += lev * c * wm
            ax += lev * (-s * wdm - ww * c)
            ay += lev * (c * wdm - ww * s)
            ddx -= lev * s * wdm
            ddy += lev * c * wdm
            w1sq += lev * w1v[m] * w1v[m]
            jm += lev * (w3v[m] + 3.0 * w1v[m] * w2v[m] + w1v[m] * w1v[m] * w1v[m])
            for a in range(n):
                gx[a] -= lev * s * gm[m, a]
                gy[a] += lev * c * gm[m, a]
                if a <= m:
                    nx[a] -= lev * s
                    ny[a] += lev * c
        speed0 = math.hypot(vx, vy)
        pushsum = 0.0
        for a in range(n):
            pushsum += math.hypot(gx[a], gy[a]) * push[a]
        acc = 1.25 * (pushsum + math.hypot(ddx, ddy)) + w1sq
        vel = speed0 + acc * dt
        for j in range(nobs):
            r = p * nobs + j
            dx = px - centers[j, 0]
            dy = py - centers[j, 1]
            d = math.hypot(dx, dy)
            dd = max(d, 1e-300)
            nv = (dx * vx + dy * vy) / dd
            na = (dx * ax + dy * ay) / dd
            for a in range(n):
                inputs[r, a] = (dx * gx[a] + dy * gy[a]) / dd
            if noise:
                s = 0.0
                for a in range(n):
                    s += abs((dx * nx[a] + dy * ny[a]) / dd) * noise_accel[a]
                worst[r] = -s
            dm = max(d - vel * dt, 0.5 * radii[r])
            lean = vel / dm
            rates[r] = jm + k * acc + lean * (3.0 * acc + k * vel + 3.0 * vel * lean)
            values[r] = nv + k * (d - radii[r])
            drift[r] = (speed0 * speed0 - nv * nv) / dd + na + k * nv

    # --- the joint rows: speeds V -+ qd, then the angle-limit HOCBFs of joints 2..n
    m1 = n - 1
    for i in range(n):
        ai = drift_acc[i]
        values[rows + i] = vmax[i] - qd[i]
        values[rows + n + i] = vmax[i] + qd[i]
        drift[rows + i] = -ai
        drift[rows + n + i] = ai
        rates[rows + i] = jerk[i]
        rates[rows + n + i] = jerk[i]
        for a in range(n):
            g = minv[i, a] * tau[a]
            inputs[rows + i, a] = -g
            inputs[rows + n + i, a] = g
        if noise:
            worst[rows + i] = -noise_accel[i]
            worst[rows + n + i] = -noise_accel[i]
        if i:
            up = rows + 2 * n + i - 1
            lo = up + m1
            values[up] = -qd[i] + k * (lim - q[i])
            values[lo] = qd[i] + k * (lim + q[i])
            drift[up] = -k * qd[i] - ai
            drift[lo] = k * qd[i] + ai
            rates[up] = jerk[i] + k * accel[i]
            rates[lo] = jerk[i] + k * accel[i]
            for a in range(n):
                g = minv[i, a] * tau[a]
                inputs[up, a] = -g
                inputs[lo, a] = g
            if noise:
                worst[up] = -noise_accel[i]
                worst[lo] = -noise_accel[i]


@numba.njit(cache=True, nogil=True)
def _barrier_terms_batch_kernel(xs: Array, args: tuple, out: Array) -> None:
    """:func:`_barrier_terms_kernel` at every row of ``xs`` into the rows of ``out``.

    ``args``: the kernel's arguments between the state and ``out`` (:func:`_kernel_args`).
    """
    for i in range(xs.shape[0]):
        _barrier_terms_kernel(xs[i], *args, out[i])


# ---------------------------------------------------------------------- the episode's obstacles
class _Obstacles(NamedTuple):
    """The episode's obstacles as the rows see them (fixed at reset)."""

    #: the centres ``C_j``, m, ``(K, 2)``
    centers: Array
    #: the radii ``r_j``, m, ``(K,)``
    radii: Array
    #: ``R_j = r_j + clearance``, m, ``(K,)``
    safe: Array
    #: ``sqrt(R_j^2 + s_i^2)`` per (cover point, obstacle), m, ``(P, K)``
    cover: Array


def _obstacles(d: TorqueArmDesign, arr: Array) -> _Obstacles:
    """The rows ``(x, y, r)`` as :class:`_Obstacles` of the design ``d``.

    The cover points keep ``sqrt(R^2 + s^2)`` so that the whole segment keeps ``R``.
    """
    centers = arr[:, :2].copy()
    radii = arr[:, 2].copy()
    safe = radii + d.clearance
    cover = np.sqrt(safe[None, :] ** 2 + d.cover_half[:, None] ** 2)
    return _Obstacles(centers, radii, safe, cover)


def _point_terms(
    d: TorqueArmDesign, o: _Obstacles, q: Array, qd: Array
) -> tuple[Array, Array, Array, Array, Array]:
    """:func:`~safe_envs.arms.kinematics.point_clearance_terms` of the cover points."""
    return point_clearance_terms(q, qd, d.lengths, d.cover_link, d.cover_frac, o.centers)


def _clearances(d: TorqueArmDesign, o: _Obstacles, q: Array) -> tuple[Array, Array, Array]:
    """:func:`~safe_envs.arms.kinematics.segment_clearances` from the inflated radii."""
    return segment_clearances(q, d.lengths, o.centers, o.safe, d.links)


# ---------------------------------------------------------------------- the rows, one by one
def _stacked_barriers(d: TorqueArmDesign, o: _Obstacles, x: Array) -> tuple[Array, Array]:
    """All barriers: ``psi_pj = dc_pj/dt + k c_pj`` per cover point, obstacle; then speeds.

    The speed rows ``V -+ qd`` and the angle-limit HOCBFs ``-+qd_i + k (joint_limit -+
    q_i)`` of the joints 2..n follow; values ``(R,)`` and gradients ``(R, 2 n)`` (a batch
    of states: a leading axis on both).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 2:
        pairs = [_stacked_barriers(d, o, row) for row in x]
        return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
    n, k = d.n, d.barrier_gain
    q, qd = x[:n], x[n:]
    dist, grad, hess_qd, _, _ = _point_terms(d, o, q, qd)
    c = dist - o.cover
    rate = grad @ qd
    rows = c.size
    m = n - 1  # the relative joints 2..n have angle limits
    values = np.empty(rows + 2 * n + 2 * m)
    values[:rows] = (rate + k * c).reshape(-1)
    values[rows : rows + n] = d.speed - qd
    values[rows + n : rows + 2 * n] = d.speed + qd
    lim = d.joint_limit
    values[rows + 2 * n : rows + 2 * n + m] = -qd[1:] + k * (lim - q[1:])
    values[rows + 2 * n + m :] = qd[1:] + k * (lim + q[1:])
    grads = np.zeros((values.shape[0], 2 * n))
    grads[:rows, :n] = (hess_qd + k * grad).reshape(rows, n)
    grads[:rows, n:] = grad.reshape(rows, n)
    eye = np.eye(n)
    grads[rows : rows + n, n:] = -eye
    grads[rows + n : rows + 2 * n, n:] = eye
    upper = slice(rows + 2 * n, rows + 2 * n + m)
    lower = slice(rows + 2 * n + m, rows + 2 * n + 2 * m)
    grads[upper, 1:n] = -k * eye[1:, 1:]
    grads[upper, n + 1 :] = -eye[1:, 1:]
    grads[lower, 1:n] = k * eye[1:, 1:]
    grads[lower, n + 1 :] = eye[1:, 1:]
    return values, grads


def _stacked_constraints(d: TorqueArmDesign, o: _Obstacles, x: Array) -> Array:
    """The constraints ``c``: link (or tip) clearances, joint speeds, joint angles."""
    n = d.n
    c, _, _ = _clearances(d, o, x[:n])
    q, qd = x[:n], x[n:]
    lim = d.joint_limit
    return np.concatenate([c.reshape(-1), d.speed - qd, d.speed + qd, lim - q[1:], lim + q[1:]])


def _constraint_grad(n: int, grad: Array, j: int) -> Array:
    """The gradient of constraint ``j`` given the clearances' gradients ``grad`` at ``x``."""
    links, k = grad.shape[:2]
    out = np.zeros(2 * n)
    r = links * k
    if j < r:
        out[:n] = grad.reshape(r, n)[j]
    elif j < r + n:
        out[n + j - r] = -1.0
    elif j < r + 2 * n:
        out[n + j - r - n] = 1.0
    elif j < r + 3 * n - 1:
        out[1 + j - r - 2 * n] = -1.0
    else:
        out[1 + j - r - 3 * n + 1] = 1.0
    return out


def _remembered(
    memo: dict[str, tuple[bytes, Any]], what: str, x: Array, compute: Callable[[], Any]
) -> tuple[Any, dict[str, tuple[bytes, Any]]]:
    """``compute()`` unless ``memo`` holds ``what`` at the state ``x``; and the memo after.

    The per-row callables (``Barrier.h``, ``grad``, ``rate_bound`` of each of the
    spec's rows) each need the whole stacked computation at ``x``; a caller that walks
    the rows at one state (the spec's validation at every reset, the generic
    composition) pays for it once instead of once per row. Keyed by the state's bytes,
    one entry per ``what`` (and period). The memo is never changed in place: a new one
    comes back, so that a shallow copy of the env (each native sub-environment) keeps
    its own.
    """
    key = x.tobytes()
    hit = memo.get(what)
    if hit is not None and hit[0] == key:
        return hit[1], memo
    value = compute()
    return value, {**memo, what: (key, value)}


def _jerk_bound(d: TorqueArmDesign, speed: Array) -> Array:
    """``|qddd_k|`` under a held torque while every joint speed stays below ``speed``.

    ``qddd = d/dt M(q)^{-1} (tau + w - C qd - N - D qd)`` along the flow,
    sampled (:func:`~safe_envs.torque_arm.dynamics._jerk_table`: 4,000 poses, speeds and
    corners of the spec's torque box plus noise per speed cap, raised by 25%) for caps
    of 5% to 150% of the speed limit; the cap used is the smallest one at or above
    ``max_k speed_k / V_k``.
    """
    ratio = float(np.max(speed / d.speed))
    i = int(np.searchsorted(JERK_CAPS, ratio - 1e-12))
    if i >= len(JERK_CAPS):
        # beyond: cubic growth (numpy's power: inf, not OverflowError, for absurd speeds)
        return d.jerk_table[-1] * float(np.power(ratio / JERK_CAPS[-1], 3.0))
    return d.jerk_table[i]


def _rate_bounds(d: TorqueArmDesign, o: _Obstacles, x: Array, dt: float) -> Array:
    """``M`` of every barrier over one period from ``x`` (the env's docstring, "Safety").

    For a cover point ``X`` at distance ``d`` from a centre, ``psi`` differentiates
    ``d`` twice, so ``d/ds dpsi/ds = d3 + k d2`` (``dj`` the ``j``-th time
    derivative) with ``|d3| <= |X3| + 3 |X1| |X2| / d + 3 |X1|^3 / d^2`` and
    ``|d2| <= |X2| + |X1|^2 / d``. Over the period ``|X1| <= |G qd| + dt |X2|``,
    ``|X2| <= 1.25 (sum_k |(G M^-1)_k| (s tau_k + w_k) + |G M^-1 bias|) + l . w1^2``
    (the point's Jacobian ``G`` and ``M^-1`` at ``x``, 25% for their change over
    the period, ``s`` the spec's action box, ``w1`` the absolute-angle speed bounds) and
    ``|X3| <= l . (w3 + 3 w1 w2 + w1^3)`` from the joint acceleration and jerk bounds.
    """
    n, k = d.n, d.barrier_gain
    q, qd = x[:n], x[n:]
    dist, _, _, speed0, G = _point_terms(d, o, q, qd)
    mass, bias = d.dynamics.mass_and_bias(q, qd)
    minv = np.linalg.inv(mass)
    A = d.accel
    speed = np.abs(qd) + A * dt  # joint speeds over the period
    jerk = _jerk_bound(d, speed)
    cum = d.cum
    w1, w2, w3 = cum @ speed, cum @ A, cum @ jerk  # absolute-angle rate bounds
    L = d.levers  # (P, n)
    gm = G @ minv  # (P, 2, n): joint torques to point accelerations
    push = np.sqrt(np.einsum("pdk,pdk->pk", gm, gm)) @ (
        d.action_bound * d.max_torque + d.torque_noise
    )
    drag = gm @ bias
    acc = 1.25 * (push + np.hypot(drag[:, 0], drag[:, 1])) + L @ (w1 * w1)
    vel = speed0 + acc * dt
    jrk = L @ (w3 + 3 * w1 * w2 + w1**3)
    dmin = np.maximum(dist - (vel * dt)[:, None], 0.5 * o.cover)
    third = jrk[:, None] + 3 * (vel * acc)[:, None] / dmin + 3 * (vel**3)[:, None] / dmin**2
    second = acc[:, None] + (vel * vel)[:, None] / dmin
    rows = third + k * second
    limits = jerk[1:] + k * A[1:]  # d/ds of -+(qdd_i + k qd_i)
    return np.concatenate([rows.reshape(-1), jerk, jerk, limits, limits])


# ---------------------------------------------------------------------- the one-pass terms
def _kernel_args(d: TorqueArmDesign, o: _Obstacles) -> tuple[Array, ...]:
    """The arguments of :func:`_barrier_terms_kernel` but the state and ``out``."""
    dyn = d.dynamics
    noise = d.torque_noise > 0
    n = d.n
    consts = np.concatenate(
        [d.max_torque, d.accel, d.accel * d.dt, d.speed,
         d.noise_accel if noise else np.zeros(n),
         (d.action_bound * d.max_torque + d.torque_noise) / d.max_torque,
         dyn.gravity_moment, dyn.friction,
         dyn.armature, np.diag(dyn.W) + dyn.inertia,
         [d.dt, d.joint_limit, d.barrier_gain, 1.0 if noise else 0.0]]
    )  # fmt: skip
    return tuple(
        np.ascontiguousarray(a, dtype=np.float64)
        for a in (consts, dyn.W, d.levers, o.centers, o.cover.reshape(-1), d.jerk_table,
                  JERK_CAPS)
    )  # fmt: skip


def _row_count(d: TorqueArmDesign, o: _Obstacles) -> int:
    """The rows: one per (cover point, obstacle), the 2 n speed rows, 2 (n - 1) angle rows."""
    return d.levers.shape[0] * o.centers.shape[0] + 4 * d.n - 2


def _flat_terms(args: tuple[Array, ...], size: int, x: Array) -> Array:
    """The kernel's flat terms at ``x`` (``size`` floats); a batch ``(N, 2 n)`` gives ``(N, size)``.

    Each row of a batch is the single state's numbers.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 2:
        out = np.empty((x.shape[0], size))
        _barrier_terms_batch_kernel(np.ascontiguousarray(x), args, out)
        return out
    out = np.empty(size)
    _barrier_terms_kernel(x, *args, out)
    return out


def _split_terms(t: Array, k: int, n: int) -> BarrierTerms:
    """The flat terms ``t`` of ``k`` rows and ``n`` inputs as views in a :class:`BarrierTerms`."""
    return BarrierTerms(
        t[:k], t[k : 2 * k], t[2 * k : (2 + n) * k].reshape(k, n),
        t[(2 + n) * k : (3 + n) * k], t[(3 + n) * k :],
    )  # fmt: skip


# ---------------------------------------------------------------------- the spec's other parts
def _row_names(d: TorqueArmDesign, count: int) -> tuple[list[tuple[str, str]], ...]:
    """``(name, description)`` of every barrier and every constraint, for ``count`` obstacles."""
    n = d.n
    speed_names = [f"speed{k}_upper" for k in range(n)] + [f"speed{k}_lower" for k in range(n)]
    limit_names = [f"joint{k}_upper" for k in range(1, n)]
    limit_names += [f"joint{k}_lower" for k in range(1, n)]
    point_names = [
        f"link{i}@{t:.2f}_obstacle{j}"
        for i, t in zip(d.cover_link, d.cover_frac, strict=True)
        for j in range(count)
    ]
    links = range(n) if d.links else [n - 1]
    link_names = [f"link{i}_obstacle{j}" for i in links for j in range(count)]
    point = f"dc/dt + k c of a cover point, k = {d.barrier_gain:.4g} 1/s (HOCBF)"
    limit = "joint-angle limit -+qd + k (limit -+ q) (HOCBF)"
    barriers = [(name, point) for name in point_names]
    barriers += [(name, "joint-speed limit V -+ qd") for name in speed_names]
    barriers += [(name, limit) for name in limit_names]
    constraints = [(name, "segment-to-disk clearance") for name in link_names]
    constraints += [(name, "joint speed") for name in speed_names]
    constraints += [(name, "joint angle") for name in limit_names]
    return barriers, constraints


def _as_barriers(
    rows: list[tuple[str, str]],
    h: Callable[[int, Array], Array],
    grad: Callable[[int, Array], Array],
    rate_bound: Callable[[int, Array, float], Array] | None = None,
) -> tuple[Barrier, ...]:
    """One :class:`~safe_envs.spec.Barrier` per ``(name, description)`` of ``rows``.

    Row ``j``'s callables are ``h(j, x)``, ``grad(j, x)`` and ``rate_bound(j, x, dt)``.
    """
    return tuple(
        Barrier(
            name=name,
            h=functools.partial(h, j),
            grad=functools.partial(grad, j),
            rate_bound=None if rate_bound is None else functools.partial(rate_bound, j),
            description=description,
        )
        for j, (name, description) in enumerate(rows)
    )


def _disturbance(d: TorqueArmDesign) -> Disturbance | None:
    """The torque noise as a box of joint accelerations ``max_q |M^-1| torque_noise``."""
    if not d.torque_noise > 0:
        return None
    n = d.n
    return Disturbance(
        matrix=np.vstack([np.zeros((n, n)), np.eye(n)]),
        low=-d.noise_accel,
        high=d.noise_accel,
        names=tuple(f"joint_accel_noise_{i}" for i in range(n)),
        units="rad/s^2 (torque noise through max_q |M^-1|)",
    )


def _state_box(d: TorqueArmDesign) -> tuple[Array, Array]:
    """The states the spec is declared on: angles within their limits, speeds up to 1.05 V."""
    n = d.n
    speed_box = d.speed * 1.05
    return (
        np.concatenate([[-math.pi], -d.joint_limit * np.ones(n - 1), -speed_box]),
        np.concatenate([[math.pi], d.joint_limit * np.ones(n - 1), speed_box]),
    )


def _reach_clf(d: TorqueArmDesign, target: Array, x: Array) -> Array:
    """The task CLF ``V = ||p(q + T_c qd) - p_target||^2`` (m^2)."""
    n = d.n
    p = forward_kinematics(x[:n] + CLF_HORIZON * x[n:], d.lengths)
    e = p - target
    return e @ e


def _reach_clf_grad(d: TorqueArmDesign, target: Array, x: Array) -> Array:
    """The gradient of :func:`_reach_clf` in ``x``."""
    n = d.n
    look = x[:n] + CLF_HORIZON * x[n:]
    e = forward_kinematics(look, d.lengths) - target
    gq = 2 * jacobian(look, d.lengths).T @ e
    return np.concatenate([gq, CLF_HORIZON * gq])
