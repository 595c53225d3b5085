r"""Analytic bounds on the arm's dynamics over every pose: what the certificate reads.

Each bound holds for every joint angle ``q`` (no sampling, no grid) and costs
``O(n^3)`` for ``n`` links; ``tests/torque_arm/test_torque_arm_bounds.py`` checks
each against dense random sampling. Notation of
:class:`~safe_envs.torque_arm.dynamics.ArmDynamics`: absolute angles ``theta = S q``
(``S`` lower-triangular ones), ``M^theta_ab(q) = W_ab cos(theta_a - theta_b) + I_a
delta_ab`` with ``W = L^T diag(m) L`` (``L_ik >= 0`` the levers, ``L_ii > 0``), ``M(q) =
S^T M^theta S + diag(J)`` (``J`` the armature), and the bias ``C qd + N + D qd = S^T h +
D qd`` with ``h_k = sum_l W_kl sin(theta_k - theta_l) thetad_l^2 + g_k cos(theta_k)``
(``g_k`` the gravity moments, ``D = diag(d)`` the friction). For joint-speed bounds
``|qd_m| <= v_m`` the absolute rates obey ``|thetad_l| <= Omega_l = sum_{m <= l} v_m``
and ``|thetad_a - thetad_b| <= Delta_ab = sum_{min(a,b) < m <= max(a,b)} v_m``; for
joint-acceleration bounds ``alpha_m`` likewise ``|thetadd_l| <= Lambda_l = sum_{m <= l}
alpha_m``.

1. *Mass rows* (:func:`mass_row_bound`): ``|M_ij(q)| <= sum_{a >= i, b >= j} |M^theta_ab|
   + J_i delta_ij <= M_ij(0)``, since every ``W_ab``, ``I_a``, ``J_i`` is non-negative and
   ``|cos| <= 1``; so ``max_q sum_j |M_ij(q)| = sum_j M_ij(0)``, attained at the
   stretched pose: the bound is exact.
2. *Inertia floor* (:func:`inertia_floor`): ``M^theta(q) = (W + diag(I)) o C(q)``
   (Hadamard product) with ``C_ab = cos(theta_a - theta_b)``, and ``C = c c^T + s s^T``
   (``c, s`` the cosines and sines of ``theta``) is positive semidefinite with a unit
   diagonal. For a diagonal ``F`` with ``W + diag(I) - F >= 0`` (Loewner order) Schur's
   product theorem gives ``(W + diag(I) - F) o C >= 0``, and ``F o C = F``: so
   ``M^theta(q) >= F`` and ``M(q) >= M_F = S^T F S + diag(J)`` for every ``q``. Two
   such ``F``: ``diag(I) + lambda_min(W) 1`` and ``diag(I) + beta diag(W)`` with ``beta``
   the smallest eigenvalue of ``diag(W)^{-1/2} W diag(W)^{-1/2}`` (``W`` is positive
   definite: ``L`` is triangular with a positive diagonal, so both are positive).
   Inversion reverses the order of positive definite matrices: ``M(q)^{-1} <= P_F =
   M_F^{-1}``, so ``(M^{-1})_kk <= u_k = min_F (P_F)_kk``, ``|(M^{-1})_kj| <= sqrt(u_k
   u_j)`` (a principal 2 x 2 minor of ``M^{-1}`` is non-negative) and ``r^T M^{-1} r <=
   r^T P_F r <= sum_ij |P_F,ij| R_i R_j`` for ``|r_i| <= R_i``. Off the diagonal also
   ``X = P_F - M^{-1} >= 0``, so ``|(M^{-1})_kj| <= |P_F,kj| + sqrt(X_kk X_jj)``, and
   ``X_kk <= P_F,kk - 1 / M_kk(0)`` (for positive definite ``M``, ``(M^{-1})_kk M_kk >=
   1`` by Cauchy-Schwarz, and ``M_kk(q) <= M_kk(0)`` by item 1): ``E_kj``, the smaller
   of the two, bounds ``|(M^{-1})_kj|`` (``E_kk = u_k``).
3. *Image of a box* (:func:`inverse_mass_image`): for ``|r_j| <= R_j``, ``|(M^{-1}
   r)_k| <= sum_j |(M^{-1})_kj| R_j <= sum_j E_kj R_j``, and by
   Cauchy-Schwarz in the inner product of ``M^{-1}``, ``|e_k^T M^{-1} r| <= sqrt(e_k^T
   M^{-1} e_k) sqrt(r^T M^{-1} r) <= sqrt(u_k) sqrt(min_F sum_ij |P_F,ij| R_i R_j)``;
   the smaller of the two.
4. *Bias* (:func:`bias_bound`): ``bias_i = sum_{k >= i} h_k + d_i qd_i``. In ``sum_{k
   >= i} sum_{l >= i}`` the terms ``(k, l)`` and ``(l, k)`` pair to ``W_kl sin(theta_k
   - theta_l) (thetad_l^2 - thetad_k^2)`` (``k < l``; the diagonal ones vanish), and
   ``|thetad_l^2 - thetad_k^2| = |thetad_l - thetad_k| |thetad_l + thetad_k| <=
   min(Delta_kl (Omega_k + Omega_l), max(Omega_k, Omega_l)^2)``; the terms ``l < i``
   are at most ``W_kl Omega_l^2``, gravity at most ``|g_k|``, friction ``d_i v_i``.
5. *Accelerations* (:func:`acceleration_bound`): ``qdd = M^{-1} r`` with ``r = tau + w
   - bias``, ``|r_j| <= tau_j + w_j + B_j``: item 3.
6. *Jerk under a held torque* (:func:`jerk_bound`): ``tau + w`` constant over the
   period, so ``d/dt qdd = M^{-1} (-d/dt bias - Mdot qdd)`` with ``Mdot qdd = S^T
   Mdot^theta thetadd``, ``|Mdot^theta_ab| = W_ab |sin(.)| |thetad_a - thetad_b| <=
   W_ab Delta_ab``, hence ``|(Mdot qdd)_i| <= sum_{a >= i} sum_{b != a} W_ab Delta_ab
   Lambda_b``; ``d/dt h_k = sum_l W_kl (cos(.) (thetad_k - thetad_l) thetad_l^2 + 2
   sin(.) thetad_l thetadd_l) - g_k sin(theta_k) thetad_k`` is at most ``sum_{l != k}
   W_kl (Delta_kl Omega_l^2 + 2 Omega_l Lambda_l) + |g_k| Omega_k``, and the friction's
   ``d_i alpha_i``; item 3 maps the sum through ``M^{-1}``. Every term is a polynomial
   of degree at most 3 in the speed bounds with non-negative coefficients (the
   accelerations grow with the speeds' squares through the bias), so scaling the speeds
   by ``r >= 1`` scales the bound by at most ``r^3``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from safe_envs.spec import Array
from safe_envs.torque_arm.dynamics import ArmDynamics

__all__ = [
    "InertiaFloor",
    "acceleration_bound",
    "bias_bound",
    "inertia_floor",
    "inverse_mass_image",
    "jerk_bound",
    "mass_row_bound",
]


class InertiaFloor(NamedTuple):
    """Bounds on ``M(q)^{-1}`` over every pose (the module docstring, item 2)."""

    #: ``u_k >= (M(q)^{-1})_kk`` for every ``q``, ``(n,)``
    diag: Array
    #: the matrices ``P_F = M_F^{-1}`` with ``M(q)^{-1} <= P_F`` for every ``q``, ``(F, n, n)``
    inverses: Array
    #: ``E_kj >= |(M(q)^{-1})_kj|`` for every ``q``, ``(n, n)``
    elementwise: Array


def mass_row_bound(dyn: ArmDynamics) -> Array:
    """``max_q sum_j |M_ij(q)|`` per joint ``i``: the row sums of ``M(0)`` (item 1, exact)."""
    return dyn.mass_matrix(np.zeros(dyn.n)).sum(axis=1)


def inertia_floor(dyn: ArmDynamics) -> InertiaFloor:
    """The floors ``M(q) >= S^T F S + diag(J)`` and what they bound of ``M^{-1}`` (item 2)."""
    n = dyn.n
    w = dyn.W
    tri = np.tril(np.ones((n, n)))
    scale = 1.0 / np.sqrt(np.diag(w))
    lowest = max(float(np.linalg.eigvalsh(w)[0]) * (1 - 1e-9), 0.0)
    beta = max(float(np.linalg.eigvalsh(scale[:, None] * w * scale[None, :])[0]) * (1 - 1e-9), 0.0)
    floors = (dyn.inertia + lowest, dyn.inertia + beta * np.diag(w))
    inverses = np.stack(
        [np.linalg.inv(tri.T @ np.diag(f) @ tri + np.diag(dyn.armature)) for f in floors]
    )
    diag = np.min(np.diagonal(inverses, axis1=1, axis2=2), axis=0)
    root = np.sqrt(diag)
    elementwise = np.outer(root, root)
    stretched = np.diag(dyn.mass_matrix(np.zeros(n)))
    for p in inverses:
        room = np.sqrt(np.maximum(np.diag(p) - 1.0 / stretched, 0.0))
        elementwise = np.minimum(elementwise, np.abs(p) + np.outer(room, room))
    np.fill_diagonal(elementwise, diag)
    return InertiaFloor(diag, inverses, elementwise)


def inverse_mass_image(floor: InertiaFloor, box: Array) -> Array:
    """``max |(M(q)^{-1} r)_k|`` over every pose and ``|r_j| <= box_j``, bounded (item 3)."""
    box = np.asarray(box, dtype=np.float64)
    quadratic = float(np.min(np.einsum("i,fij,j->f", box, np.abs(floor.inverses), box)))
    return np.minimum(floor.elementwise @ box, np.sqrt(floor.diag * max(quadratic, 0.0)))


def _rate_bounds(speed: Array) -> tuple[Array, Array]:
    """``Omega_l`` (absolute rates) and ``Delta_ab`` (their differences) for ``|qd| <= speed``."""
    omega = np.cumsum(speed)
    prefix = np.concatenate([[0.0], omega])
    idx = np.arange(speed.shape[0])
    hi, lo = np.maximum.outer(idx, idx), np.minimum.outer(idx, idx)
    return omega, prefix[hi + 1] - prefix[lo + 1]


def bias_bound(dyn: ArmDynamics, speed: Array) -> Array:
    """``max |C qd + N + D qd|_i`` over every pose and ``|qd| <= speed``, bounded (item 4)."""
    n = dyn.n
    w = dyn.W
    omega, delta = _rate_bounds(np.asarray(speed, dtype=np.float64))
    pair = np.minimum(
        delta * (omega[:, None] + omega[None, :]), np.maximum.outer(omega, omega) ** 2
    )
    out = np.empty(n)
    gravity = np.abs(dyn.gravity_moment)
    for i in range(n):
        inner = np.triu(w[i:, i:] * pair[i:, i:], 1).sum()
        outer = (w[i:, :i] * omega[None, :i] ** 2).sum()
        out[i] = inner + outer + gravity[i:].sum() + dyn.friction[i] * speed[i]
    return out


def acceleration_bound(dyn: ArmDynamics, floor: InertiaFloor, speed: Array, push: Array) -> Array:
    """``max |qdd_k|`` for torques ``|tau + w| <= push`` and ``|qd| <= speed`` (item 5)."""
    return inverse_mass_image(floor, np.asarray(push) + bias_bound(dyn, speed))


def jerk_bound(dyn: ArmDynamics, floor: InertiaFloor, speed: Array, accel: Array) -> Array:
    """``max |d/dt qdd_k|`` under a held torque, ``|qd| <= speed``, ``|qdd| <= accel`` (item 6)."""
    n = dyn.n
    w = dyn.W
    speed = np.asarray(speed, dtype=np.float64)
    omega, delta = _rate_bounds(speed)
    lam = np.cumsum(accel)
    off = w * (1.0 - np.eye(n))
    mdot = np.cumsum(((off * delta) @ lam)[::-1])[::-1]  # sum over a >= i
    hdot = (off * delta) @ (omega**2) + 2.0 * off @ (omega * lam)
    hdot = hdot + np.abs(dyn.gravity_moment) * omega
    bdot = np.cumsum(hdot[::-1])[::-1] + dyn.friction * accel
    return inverse_mass_image(floor, mdot + bdot)
