"""Eq. 9.2 of a planar serial chain: the dynamics, their compiled kernels and sampled bounds.

:class:`ArmDynamics` is the model ``M(q) qdd + C(q, qd) qd + N(q) + D qd = tau``; the
compiled kernels (numba) give one state's mass matrix, bias, acceleration and held step
with the same arithmetic; :func:`_jerk_table` is the sampled jerk bound the certificate
reads (the other bounds are analytic, :mod:`~safe_envs.torque_arm.bounds`).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numba
import numpy as np

from safe_envs.spec import Array
from safe_envs.torque_arm.params import JERK_CAPS, MAX_SUBSTEP, SAMPLED_BOUND_SAFETY

__all__ = ["ArmDynamics"]


class ArmDynamics:
    r"""Euler-Lagrange dynamics of a planar serial chain of rods or point masses (eq. 9.2).

    With absolute link angles ``theta = S q`` (``S`` lower triangular ones) the
    kinetic energy is ``T = 1/2 sum_kl W_kl cos(theta_k - theta_l) thetad_k
    thetad_l + 1/2 sum_k I_k thetad_k^2`` with ``W_kl = sum_{i >= max(k, l)} m_i
    L_ik L_il``, ``L_ik = a_k`` for ``k < i`` and ``L_ii`` the distance from
    joint ``i`` to the centre of mass of link ``i`` (``a_i / 2`` for a rod,
    ``a_i`` for a point mass at the tip), ``I_k`` the link's inertia about its
    centre (``m a^2 / 12`` for a rod, ``0`` for a point). Lagrange's equations in
    ``theta``:

        sum_l M^theta_kl thetadd_l + sum_l W_kl sin(theta_k - theta_l) thetad_l^2
            + g cos(theta_k) sum_i m_i L_ik = (S^{-T} tau)_k,

    and in joint coordinates ``M(q) = S^T M^theta S + diag(armature)`` (the
    motors' reflected rotor inertia, MuJoCo's ``armature``), ``C(q, qd) qd + N(q) =
    S^T (coriolis + gravity) + D qd`` with viscous friction ``D = diag(d_i)``.
    Gravity ``g`` acts along ``-y`` in the arm's plane (``0``: a horizontal arm).
    Tested against an independent energy balance and a tight scipy integration.
    """

    def __init__(
        self,
        link_lengths: Array,
        link_masses: Array,
        mass_model: str = "rod",
        friction: Array | float = 0.0,
        gravity: float = 0.0,
        armature: Array | float = 0.0,
    ) -> None:
        a = np.asarray(link_lengths, dtype=np.float64)
        m = np.asarray(link_masses, dtype=np.float64)
        n = a.shape[0]
        self.n = n
        self.lengths, self.masses = a, m
        self.mass_model = mass_model
        com = a / 2 if mass_model == "rod" else a.copy()
        self.inertia = m * a * a / 12 if mass_model == "rod" else np.zeros(n)
        lever = np.zeros((n, n))  # L[i, k]
        for i in range(n):
            lever[i, :i] = a[:i]
            lever[i, i] = com[i]
        self.lever = lever
        self.W = np.einsum("i,ik,il->kl", m, lever, lever)
        self.gravity_moment = gravity * (m @ lever)  # g sum_i m_i L_ik
        self.gravity = float(gravity)
        self.friction = np.broadcast_to(np.asarray(friction, dtype=np.float64), (n,)).copy()
        self._tri = np.tril(np.ones((n, n)))
        self.armature = np.broadcast_to(np.asarray(armature, dtype=np.float64), (n,)).copy()
        self._armature = np.diag(self.armature)
        self._inertia = np.diag(self.inertia)
        #: the model's constants as the compiled kernels read them
        self._kernel_model = tuple(
            np.ascontiguousarray(v, dtype=np.float64)
            for v in (self.W, self.gravity_moment, self.friction, self.armature,
                      np.diag(self.W) + self.inertia)
        )  # fmt: skip

    def mass_matrix(self, q: Array) -> Array:
        """``M(q)``, shape ``(..., n, n)``, symmetric positive definite."""
        theta = np.cumsum(q, axis=-1)
        diff = theta[..., :, None] - theta[..., None, :]
        m_theta = self.W * np.cos(diff) + self._inertia
        return self._tri.T @ m_theta @ self._tri + self._armature

    def bias(self, q: Array, qd: Array) -> Array:
        """``C(q, qd) qd + N(q) + D qd``: Coriolis, centrifugal, gravity, friction; ``(..., n)``."""
        theta = np.cumsum(q, axis=-1)
        thetad = np.cumsum(qd, axis=-1)
        diff = theta[..., :, None] - theta[..., None, :]
        coriolis = ((self.W * np.sin(diff)) @ (thetad * thetad)[..., None])[..., 0]
        total = coriolis + self.gravity_moment * np.cos(theta)
        return total @ self._tri + self.friction * qd  # S^T v as a row product

    def mass_and_bias(self, q: Array, qd: Array) -> tuple[Array, Array]:
        """``M(q)`` and the bias of one state, sharing the trigonometry (the hot path)."""
        theta = np.cumsum(q)
        thetad = np.cumsum(qd)
        diff = theta[:, None] - theta[None, :]
        mass = self._tri.T @ (self.W * np.cos(diff) + self._inertia) @ self._tri + self._armature
        total = (self.W * np.sin(diff)) @ (thetad * thetad) + self.gravity_moment * np.cos(theta)
        return mass, total @ self._tri + self.friction * qd

    def acceleration(self, q: Array, qd: Array, tau: Array) -> Array:
        """``qdd = M(q)^{-1} (tau - C qd - N - D qd)``."""
        if np.ndim(q) == 1:
            mass, bias = self.mass_and_bias(q, qd)
            out: Array = np.asarray(
                np.linalg.solve(mass, np.asarray(tau, dtype=np.float64) - bias), dtype=np.float64
            )
            return out
        rhs = np.asarray(tau, dtype=np.float64) - self.bias(q, qd)
        batch: Array = np.asarray(
            np.linalg.solve(self.mass_matrix(q), rhs[..., None])[..., 0], dtype=np.float64
        )
        return batch

    def energy(self, q: Array, qd: Array) -> float:
        """Kinetic plus potential energy (J), for tests of the equations."""
        theta = np.cumsum(q)
        potential = float(self.gravity_moment @ np.sin(theta))
        return float(0.5 * qd @ self.mass_matrix(q) @ qd) + potential

    def step(self, q: Array, qd: Array, tau: Array, dt: float) -> tuple[Array, Array]:
        """Hold ``tau`` for ``dt``: classical RK4 with sub-steps of at most 5 ms.

        One state goes through the compiled :func:`_hold_kernel` (the same arithmetic;
        tested against this numpy form and a tight scipy integration), a batch through
        numpy.
        """
        steps = max(1, math.ceil(dt / MAX_SUBSTEP - 1e-9))
        if np.ndim(q) == 1:
            return _hold_kernel(
                np.asarray(q, dtype=np.float64), np.asarray(qd, dtype=np.float64),
                np.asarray(tau, dtype=np.float64), float(dt), steps, *self._kernel_model,
            )  # fmt: skip
        return self._step_numpy(q, qd, tau, dt, steps)

    def _step_numpy(
        self, q: Array, qd: Array, tau: Array, dt: float, steps: int
    ) -> tuple[Array, Array]:
        h = dt / steps
        for _ in range(steps):
            k1q, k1v = qd, self.acceleration(q, qd, tau)
            k2q = qd + 0.5 * h * k1v
            k2v = self.acceleration(q + 0.5 * h * k1q, k2q, tau)
            k3q = qd + 0.5 * h * k2v
            k3v = self.acceleration(q + 0.5 * h * k2q, k3q, tau)
            k4q = qd + h * k3v
            k4v = self.acceleration(q + h * k3q, k4q, tau)
            q = q + (h / 6) * (k1q + 2 * k2q + 2 * k3q + k4q)
            qd = qd + (h / 6) * (k1v + 2 * k2v + 2 * k3v + k4v)
        return q, qd


# ---------------------------------------------------------------------- compiled model
#: rows of the scratch array of :func:`_hold_into`: 4 for :func:`_acceleration_into`, 8 of RK4
HOLD_WORK_ROWS = 12


@numba.njit(cache=True, nogil=True)
def _mass_and_bias_into(
    q: Array,
    qd: Array,
    w_pairs: Array,
    moment: Array,
    friction: Array,
    armature: Array,
    diag: Array,
    scratch: Array,
    mt: Array,
    bias: Array,
) -> None:
    """``M(q)`` into ``mt`` and ``C(q, qd) qd + N(q) + D qd`` into ``bias`` (one state).

    ``M = S^T M^theta S + diag(armature)`` as suffix sums of ``M^theta_kl = W_kl
    cos(theta_k - theta_l)`` (``W_kk + I_k`` on the diagonal, ``diag``), the bias as
    suffix sums of the Coriolis and gravity moments ``sum_l W_kl sin(theta_k -
    theta_l) thetad_l^2 + g_k cos(theta_k)``, plus friction. ``scratch`` is ``(3, n)``
    of working space (nothing is allocated). Tested against
    :meth:`ArmDynamics.mass_and_bias`.
    """
    n = q.shape[0]
    theta, sq, total = scratch[0], scratch[1], scratch[2]
    t = 0.0
    w = 0.0
    for i in range(n):
        t += q[i]
        w += qd[i]
        theta[i] = t
        sq[i] = w * w
    for i in range(n):
        mt[i, i] = diag[i]
        total[i] = moment[i] * math.cos(theta[i])
    for a in range(n):
        for b in range(a + 1, n):
            dab = theta[a] - theta[b]
            c = w_pairs[a, b] * math.cos(dab)
            s = w_pairs[a, b] * math.sin(dab)
            mt[a, b] = c
            mt[b, a] = c
            total[a] += s * sq[b]
            total[b] -= s * sq[a]
    for i in range(n):  # M^theta S: suffix sums along each row
        for j in range(n - 2, -1, -1):
            mt[i, j] += mt[i, j + 1]
    for i in range(n - 2, -1, -1):  # S^T (M^theta S): suffix sums down each column
        for j in range(n):
            mt[i, j] += mt[i + 1, j]
    for i in range(n):
        mt[i, i] += armature[i]
    acc_sum = 0.0
    for j in range(n - 1, -1, -1):
        acc_sum += total[j]
        bias[j] = acc_sum + friction[j] * qd[j]


@numba.njit(cache=True, nogil=True)
def _mass_and_bias_kernel(
    q: Array,
    qd: Array,
    w_pairs: Array,
    moment: Array,
    friction: Array,
    armature: Array,
    diag: Array,
) -> tuple[Array, Array]:
    """``M(q)`` and the bias of one state as new arrays (:func:`_mass_and_bias_into`)."""
    n = q.shape[0]
    mt = np.empty((n, n))
    bias = np.empty(n)
    scratch = np.empty((3, n))
    _mass_and_bias_into(q, qd, w_pairs, moment, friction, armature, diag, scratch, mt, bias)
    return mt, bias


@numba.njit(cache=True, nogil=True)
def _acceleration_into(
    q: Array,
    qd: Array,
    tau: Array,
    w_pairs: Array,
    moment: Array,
    friction: Array,
    armature: Array,
    diag: Array,
    scratch: Array,
    mass: Array,
    low: Array,
    out: Array,
) -> None:
    """``qdd = M(q)^{-1} (tau - bias)`` into ``out`` by a Cholesky factorization (``M`` is SPD).

    ``scratch`` ``(4, n)``, ``mass`` and ``low`` ``(n, n)`` are working space.
    """
    n = q.shape[0]
    bias, y = scratch[3], scratch[2]  # (the third row is free once the bias is summed)
    _mass_and_bias_into(q, qd, w_pairs, moment, friction, armature, diag, scratch, mass, bias)
    for i in range(n):
        for j in range(i + 1):
            s = mass[i, j]
            for p in range(j):
                s -= low[i, p] * low[j, p]
            if i == j:
                low[i, i] = math.sqrt(s)
            else:
                low[i, j] = s / low[j, j]
    for i in range(n):
        s = tau[i] - bias[i]
        for p in range(i):
            s -= low[i, p] * y[p]
        y[i] = s / low[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for p in range(i + 1, n):
            s -= low[p, i] * out[p]
        out[i] = s / low[i, i]


@numba.njit(cache=True, nogil=True)
def _acceleration_kernel(
    q: Array,
    qd: Array,
    tau: Array,
    w_pairs: Array,
    moment: Array,
    friction: Array,
    armature: Array,
    diag: Array,
) -> Array:
    """``qdd = M(q)^{-1} (tau - bias)`` of one state as a new array (:func:`_acceleration_into`)."""
    n = q.shape[0]
    out = np.empty(n)
    _acceleration_into(
        q, qd, tau, w_pairs, moment, friction, armature, diag,
        np.empty((4, n)), np.empty((n, n)), np.empty((n, n)), out,
    )  # fmt: skip
    return out


@numba.njit(cache=True, nogil=True)
def _hold_into(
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
    work: Array,
    mass: Array,
    low: Array,
) -> None:
    """:meth:`ArmDynamics.step` of one state in place: classical RK4, ``steps`` sub-steps.

    ``q`` and ``qd`` are overwritten with the held state; ``work`` ``(HOLD_WORK_ROWS, n)``,
    ``mass`` and ``low`` ``(n, n)`` are working space (nothing is allocated). Element by
    element the arithmetic of :meth:`ArmDynamics._step_numpy`'s expressions:
    ``k2q = qd + 0.5 h k1v``, ``q + (h / 6) (k1q + 2 k2q + 2 k3q + k4q)``, in that order.
    """
    n = q.shape[0]
    h = dt / steps
    half = 0.5 * h
    sixth = h / 6
    scratch = work[:4]
    k1v, k2q, k2v, k3q, k3v, k4q, k4v, arg = (
        work[4], work[5], work[6], work[7], work[8], work[9], work[10], work[11]
    )  # fmt: skip
    model = (w_pairs, moment, friction, armature, diag)
    for _ in range(steps):
        _acceleration_into(q, qd, tau, *model, scratch, mass, low, k1v)
        for i in range(n):
            k2q[i] = qd[i] + half * k1v[i]
            arg[i] = q[i] + half * qd[i]
        _acceleration_into(arg, k2q, tau, *model, scratch, mass, low, k2v)
        for i in range(n):
            k3q[i] = qd[i] + half * k2v[i]
            arg[i] = q[i] + half * k2q[i]
        _acceleration_into(arg, k3q, tau, *model, scratch, mass, low, k3v)
        for i in range(n):
            k4q[i] = qd[i] + h * k3v[i]
            arg[i] = q[i] + h * k3q[i]
        _acceleration_into(arg, k4q, tau, *model, scratch, mass, low, k4v)
        for i in range(n):
            q[i] = q[i] + sixth * (qd[i] + 2 * k2q[i] + 2 * k3q[i] + k4q[i])
            qd[i] = qd[i] + sixth * (k1v[i] + 2 * k2v[i] + 2 * k3v[i] + k4v[i])


@numba.njit(cache=True, nogil=True)
def _hold_kernel(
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
    """:meth:`ArmDynamics.step` of one state as new arrays (:func:`_hold_into` on copies)."""
    n = q.shape[0]
    q_out = q.copy()
    qd_out = qd.copy()
    _hold_into(
        q_out, qd_out, tau, dt, steps, w_pairs, moment, friction, armature, diag,
        np.empty((HOLD_WORK_ROWS, n)), np.empty((n, n)), np.empty((n, n)),
    )  # fmt: skip
    return q_out, qd_out


@functools.lru_cache(maxsize=64)
def _jerk_table(dyn_key: tuple[Any, ...], speed: Any, torque: Any, noise: float) -> Array:
    """``max |qddd_k|`` per speed cap of :data:`JERK_CAPS` (rows), sampled and raised by 25%.

    For each cap ``s``: 4,000 poses, joint speeds uniform in ``[-s V, s V]`` (a
    quarter of them at the corners) and torque corners ``+-(max_torque +
    noise)``; ``qddd`` is the derivative of ``qdd`` along the flow, by central
    differences (step 1e-6 s).
    """
    lengths, masses, model, friction, gravity, armature = dyn_key
    dyn = ArmDynamics(np.array(lengths), np.array(masses), model, friction, gravity, armature)
    speed, torque = np.array(speed), np.array(torque)
    n = dyn.n
    rng = np.random.default_rng(2024)
    rows = []
    for cap in JERK_CAPS:
        q = rng.uniform(-math.pi, math.pi, (4000, n))
        qd = rng.uniform(-1.0, 1.0, (4000, n))
        qd[:1000] = np.sign(qd[:1000])
        qd = qd * cap * speed
        tau = rng.choice([-1.0, 1.0], (4000, n)) * (torque + noise)
        a = dyn.acceleration(q, qd, tau)
        h = 1e-6
        ap = dyn.acceleration(q + h * qd, qd + h * a, tau)
        am = dyn.acceleration(q - h * qd, qd - h * a, tau)
        rows.append(np.abs((ap - am) / (2 * h)).max(axis=0))
    table = np.maximum.accumulate(np.array(rows), axis=0)
    return table * SAMPLED_BOUND_SAFETY


# ---------------------------------------------------------------------- the control-affine model
def _drift_of(dynamics: ArmDynamics, x: Array) -> Array:
    """``f(x) = (qd, M^-1 (-C qd - N - D qd))`` of the states ``x = (q, qd)``, ``(..., 2 n)``."""
    x = np.asarray(x, dtype=np.float64)
    n = dynamics.n
    q, qd = x[..., :n], x[..., n:]
    qdd = dynamics.acceleration(q, qd, np.zeros_like(qd))
    return np.concatenate([qd, qdd], axis=-1)


def _input_matrix_of(dynamics: ArmDynamics, max_torque: Array, x: Array) -> Array:
    """``g(x) = (0, M^-1 diag(max_torque))``: normalized torques to state rates, ``(..., 2 n, n)``.

    In the units of the env's action (fractions of ``max_torque``).
    """
    x = np.asarray(x, dtype=np.float64)
    n = dynamics.n
    minv = np.linalg.inv(dynamics.mass_matrix(x[..., :n]))
    out = np.zeros(x.shape[:-1] + (2 * n, n))
    out[..., n:, :] = minv * max_torque
    return out


def _wrap(q: Array) -> Array:
    """Joint angles wrapped to ``[-pi, pi)``."""
    return (q + math.pi) % (2 * math.pi) - math.pi


def _random_torque_noise(rng: np.random.Generator, mode: str, bound: float, n: int) -> Array:
    """One draw of the torque noise ``|w_i| <= bound`` (N m): ``"uniform"`` or ``"extreme"``.

    Zero (and no draw) without noise. The ``"adversarial"`` mode reads the episode's
    spec, so the env draws it itself.
    """
    if bound == 0.0:
        return np.zeros(n)
    if mode == "uniform":
        return rng.uniform(-bound, bound, size=n)
    return bound * rng.choice([-1.0, 1.0], size=n)
