"""TorqueArmReach's barrier rows: every term the filter reads, in one compiled pass.

:func:`_barrier_terms_kernel` computes the values, drift and input terms, worst cases and
rate bounds of every row (cover-point HOCBFs, joint speeds, joint-angle limits) at one
state; :func:`_barrier_terms_batch_kernel` runs it over a batch of states.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from safe_envs.spec import Array
from safe_envs.torque_arm.dynamics import _mass_and_bias_kernel

__all__: list[str] = []


@numba.njit(cache=True, fastmath=False, nogil=True)
def _barrier_terms_kernel(  # noqa: C901, PLR0912, PLR0915 - one pass by design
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

    What :meth:`TorqueArmReachEnv._fused_terms` returns (its docstring has the math;
    tested against the generic composition of the per-row callables to 1e-12), written
    into ``out`` (nothing to box on return: the filter calls this once per step). The
    arguments are laid out by :meth:`TorqueArmReachEnv._fused_constants`:

    Args:
        x: the state ``(q, qd)``, ``2 n``.
        consts: ``n`` each: ``max_torque``, the joint-acceleration bounds ``A``, ``A dt``,
            the speed limits ``V``, the noise's joint-acceleration bound, ``(max_torque +
            torque_noise) / max_torque``, the gravity moments, friction, armature and the
            diagonal ``W_kk + I_k``; then ``dt``, the joint limit, the gain ``k`` and 1
            when torque noise is declared (0 otherwise).
        w_pairs: ``W`` of :class:`ArmDynamics` (``n x n``).
        levers: the cover points' levers ``l_pm`` (``P x n``).
        centers: the obstacles' centres (``K x 2``).
        radii: ``sqrt(R_j^2 + s_i^2)`` per (point, obstacle) pair, point-major (``P K``).
        jerk_table: the sampled joint-jerk bounds per speed cap (:func:`_jerk_table`).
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

    ``args``: the kernel's arguments between the state and ``out``
    (``TorqueArmReachEnv._kernel_args``).
    """
    for i in range(xs.shape[0]):
        _barrier_terms_kernel(xs[i], *args, out[i])
