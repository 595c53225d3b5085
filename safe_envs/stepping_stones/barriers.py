"""The walker's barriers and constraints, the filter's rows, the backup action, the spec.

The five certified barriers (:data:`~safe_envs.stepping_stones.params.BARRIER_NAMES`) and
the five constraints (:data:`~safe_envs.stepping_stones.params.CONSTRAINT_NAMES`) as values
and gradients of a state ``x = (y, v, sx, sz, a, w, sigma_lo, sigma_hi)`` (any leading batch
shape), their rate bounds, the control-affine model ``xdot = f(x) + g(x) u``, the rows the
filter builds from them (chapter eq. 9.31 with the sampled-data margin),

    L_g h_j(x) u >= -L_f h_j(x) - min(alpha, 1/dt) h_j(x) + M_j(x, dt) dt / 2,   |u_i| <= 1,

the backup action that meets every row on the certified set, the footstep CLF of the CLF-CBF
QP (eq. 9.34), and :func:`_walker_spec`, the :class:`~safe_envs.spec.SafetySpec` built from
them. Every function takes the :class:`~safe_envs.stepping_stones.design.WalkerDesign` first.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from safe_envs.spec import Array, Barrier, BarrierTerms, Lyapunov, SafetySpec
from safe_envs.stepping_stones.design import WalkerDesign
from safe_envs.stepping_stones.params import (
    BARRIER_NAMES,
    CONSTRAINT_NAMES,
    DOMAIN_SLOPE,
    DOMAIN_SMOOTHING,
    RATE_FLOOR,
    STATE_NAMES,
)

__all__: list[str] = []


# ---------------------------------------------------------------------- barriers and constraints
def _barrier_values_and_grads(d: WalkerDesign, x: Array) -> tuple[Array, Array]:
    """The five barriers at ``x`` ``(..., 8)``: values ``(..., 5)``, gradients ``(..., 5, 8)``.

    In :data:`BARRIER_NAMES` order, with ``s = (sx, sz)``, ``b = a + w`` and ``xi = y + v /
    omega``: ``r_1 - ||s - c_1||``, ``||s - c_2|| - r_2``, ``sz - psi(sx)``, ``E(sx) - xi``,
    ``xi - xi_lo - sx``.
    """
    x = np.asarray(x, dtype=np.float64)
    y, v, sx, sz, a, w = (x[..., i] for i in range(6))
    b = a + w
    om = d.omega
    values = np.empty(x.shape[:-1] + (5,))
    grads = np.zeros(x.shape[:-1] + (5, 8))
    # outer circle: inside C_1
    half = 0.5 * (b - d.rear)
    r1 = np.sqrt(half * half + d.outer_depth**2)
    dx1, dz1 = sx - 0.5 * (b + d.rear), sz + d.outer_depth
    rho1 = np.hypot(dx1, dz1)
    values[..., 0] = r1 - rho1
    grads[..., 0, 2] = -dx1 / rho1
    grads[..., 0, 3] = -dz1 / rho1
    db1 = 0.5 * half / r1 + 0.5 * dx1 / rho1
    grads[..., 0, 4] = db1
    grads[..., 0, 5] = db1
    # inner circle: outside C_2
    k = d.inner_ratio
    q2 = math.sqrt(0.25 + k * k)
    dx2, dz2 = sx - 0.5 * a, sz + k * a
    rho2 = np.hypot(dx2, dz2)
    values[..., 1] = rho2 - q2 * a
    grads[..., 1, 2] = dx2 / rho2
    grads[..., 1, 3] = dz2 / rho2
    grads[..., 1, 4] = (-0.5 * dx2 + k * dz2) / rho2 - q2
    # floor
    values[..., 2] = sz - d.floor(sx)
    grads[..., 2, 2] = -d.floor_slope_at(sx)
    grads[..., 2, 3] = 1.0
    # capture: late and early
    xi = y + v / om
    growth = np.exp(-om * (b - sx) / d.progress)
    e = (b + d.xi_hi) * growth
    values[..., 3] = e - xi
    grads[..., 3, 0] = -1.0
    grads[..., 3, 1] = -1.0 / om
    grads[..., 3, 2] = om / d.progress * e
    grads[..., 3, 4] = growth - om / d.progress * e
    grads[..., 3, 5] = grads[..., 3, 4]
    values[..., 4] = xi - d.xi_lo - sx
    grads[..., 4, 0] = 1.0
    grads[..., 4, 1] = 1.0 / om
    grads[..., 4, 2] = -1.0
    return values, grads


def _barrier_rate_bounds(d: WalkerDesign, x: Array, dt: float) -> Array:
    """``M_j(x, dt)`` of the five barriers, shape ``(..., 5)``.

    From :class:`~safe_envs.stepping_stones.SteppingStonesEnv`'s "Safe Set": the outer
    circle's rate ``-n . u`` has ``d/ds = -|u_perp|^2 / rho >= -V_max^2 / (rho - V_max dt)``;
    the inner circle and the floor are convex in the foot's position (``M = 0``); the late
    barrier's ``E'' u_x^2 - omega^2 xi(s) >= -omega^2 xi e^{omega dt}``; the early barrier's
    ``omega^2 xi(s) >= -omega^2 max(-xi, 0) e^{omega dt}``; each plus :data:`RATE_FLOOR`.
    """
    x = np.asarray(x, dtype=np.float64)
    sx, sz, b = x[..., 2], x[..., 3], x[..., 4] + x[..., 5]
    vmax = math.hypot(d.vx, d.vz)
    rho1 = np.hypot(sx - 0.5 * (b + d.rear), sz + d.outer_depth)
    xi = x[..., 0] + x[..., 1] / d.omega
    grow = d.omega * d.omega * math.exp(d.omega * dt)
    out = np.full(x.shape[:-1] + (5,), RATE_FLOOR)
    out[..., 0] += vmax * vmax / np.maximum(rho1 - vmax * dt, 1e-9)
    out[..., 3] += grow * np.maximum(xi, 0.0)
    out[..., 4] += grow * np.maximum(-xi, 0.0)
    return out


def _constraint_values_and_grads(d: WalkerDesign, x: Array) -> tuple[Array, Array]:
    """The five constraints (:data:`CONSTRAINT_NAMES`): values and gradients, like the barriers.

    ``-sigma_lo`` and ``sigma_hi`` (the stance foot on its stone), ``reach - xi`` and ``xi -
    xi_lo`` (the capture point within the capture region), and the landing domain ``sz +
    K sp(x_c - sx)`` (``sp`` a smoothed ``max(., 0)``: negative only below the landing plane
    ahead of ``x_c``, where the impact has already happened).
    """
    x = np.asarray(x, dtype=np.float64)
    xi = x[..., 0] + x[..., 1] / d.omega
    values = np.empty(x.shape[:-1] + (5,))
    grads = np.zeros(x.shape[:-1] + (5, 8))
    values[..., 0] = -x[..., 6]
    grads[..., 0, 6] = -1.0
    values[..., 1] = x[..., 7]
    grads[..., 1, 7] = 1.0
    values[..., 2] = d.reach - xi
    grads[..., 2, 0] = -1.0
    grads[..., 2, 1] = -1.0 / d.omega
    values[..., 3] = xi - d.xi_lo
    grads[..., 3, 0] = 1.0
    grads[..., 3, 1] = 1.0 / d.omega
    t = d.domain_x - x[..., 2]
    root = np.sqrt(t * t + DOMAIN_SMOOTHING**2)
    values[..., 4] = x[..., 3] + DOMAIN_SLOPE * 0.5 * (t + root)
    grads[..., 4, 2] = -DOMAIN_SLOPE * 0.5 * (1.0 + t / root)
    grads[..., 4, 3] = 1.0
    return values, grads


def _lip_drift(d: WalkerDesign, x: Array) -> Array:
    """``f(x)``: ``ydot = v``, ``vdot = omega^2 y`` (the LIP), nothing else moves by itself."""
    x = np.asarray(x, dtype=np.float64)
    out = np.zeros_like(x)
    out[..., 0] = x[..., 1]
    out[..., 1] = d.omega * d.omega * x[..., 0]
    return out


def _swing_input(d: WalkerDesign, x: Array) -> Array:
    """``g(x)``: the swing foot's velocity ``(swing_speed u_0, lift_speed u_1)``, ``(..., 8, 2)``.

    (The certificate's ``V_x, V_z`` are these speeds times the shield's box ``box_x, box_z``.)
    """
    out = np.zeros(np.shape(x)[:-1] + (8, 2))
    out[..., 2, 0] = d.swing_speed
    out[..., 3, 1] = d.lift_speed
    return out


def _rows(d: WalkerDesign, x: Array) -> tuple[Array, Array]:
    """The filter's rows at the spec's gain, ``L_g h_j u' >= c_j``: ``Lg (..., 5, 2), c (..., 5)``.

    ``c_j = -L_f h_j - min(alpha, 1/dt) h_j + M_j dt / 2`` (robust and sampled-data, as
    :class:`~wrappers.filter.SafetyFilter` builds them with the spec's ``alpha``), in the
    certificate's action units ``u' = u / box`` (``|u'_i| <= 1``: velocities ``(V_x u'_0,
    V_z u'_1)``).
    """
    values, grads = _barrier_values_and_grads(d, x)
    lf = grads[..., 0] * x[..., 1, None] + grads[..., 1] * (d.omega**2 * x[..., 0, None])
    lg = np.stack([grads[..., 2] * d.vx, grads[..., 3] * d.vz], axis=-1)
    gain = min(d.alpha, 1.0 / d.dt)
    alpha_h = np.where(values >= 0.0, gain * values, d.alpha * values)
    c = -lf - alpha_h + 0.5 * d.dt * _barrier_rate_bounds(d, x, d.dt)
    return lg, c


def _u0_interval(lg: Array, c: Array) -> tuple[Array, Array]:
    """The ``u_0`` for which some ``u_1`` in ``[-1, 1]`` meets rows ``j`` of ``lg u >= c``.

    Fourier-Motzkin on the rows ``j`` given (``lg (..., k, 2)``, ``c (..., k)``) and the box
    ``|u_1| <= 1``: each row bounds ``u_1`` from one side by an affine function of ``u_0``
    (or bounds ``u_0`` itself); a lower and an upper bound together, or one of them and the box,
    give a half-line for ``u_0``. Returns ``(lo, hi)`` (``lo > hi``: none), before ``[0, 1]``.
    """
    shape = c.shape[:-1]
    lo, hi = np.full(shape, -math.inf), np.full(shape, math.inf)

    def half_line(p: Array, q: Array) -> None:  # p u0 >= q
        nonlocal lo, hi
        with np.errstate(divide="ignore", invalid="ignore"):
            r = q / p
        lo = np.where(p > 0, np.maximum(lo, r), lo)
        hi = np.where(p < 0, np.minimum(hi, r), hi)
        lo = np.where((p == 0) & (q > 0), math.inf, lo)

    k = c.shape[-1]
    # row j: g0 u0 + g1 u1 >= c: with g1 > 0, u1 >= (c - g0 u0) / g1; with g1 < 0, u1 <= same
    for j in range(k):
        g0, g1, cj = lg[..., j, 0], lg[..., j, 1], c[..., j]
        # against the box: a lower bound <= 1 (g1 > 0): g0 u0 >= c - g1; an upper >= -1 (g1 < 0):
        # (c - g0 u0) / g1 >= -1  <=>  g0 u0 >= c + g1 (g1 < 0 flips it); g1 = 0: g0 u0 >= c
        half_line(g0, np.where(g1 > 0, cj - g1, np.where(g1 < 0, cj + g1, cj)))
        for i in range(k):
            h0, h1, ci = lg[..., i, 0], lg[..., i, 1], c[..., i]
            # lower bound from j (g1 > 0) <= upper bound from i (h1 < 0):
            # (cj - g0 u0) / g1 <= (ci - h0 u0) / h1, times g1 (-h1) > 0:
            # -(cj - g0 u0) h1 <= -(ci - h0 u0) g1  <=>  (g0 h1 - h0 g1)... rearranged below
            pair = (g1 > 0) & (h1 < 0)
            p = -(g0 * h1) + h0 * g1  # coefficient of u0 in: p u0 >= q
            q = -(cj * h1) + ci * g1
            half_line(np.where(pair, p, 0.0), np.where(pair, q, -1.0))
    return lo, hi


def _backup_action(d: WalkerDesign, x: Array) -> Array:
    """The certificate's constructive action (the spec's ``backup``), shape ``(..., 2)``.

    The timing barriers involve ``u_0`` alone: the late barrier bounds it from below, the early
    barrier from above. The circles' and the floor's rows, with ``|u_1| <= 1``, admit an interval
    of ``u_0`` (:func:`_u0_interval`). The midpoint of the intersection of both with ``[0, 1]``
    is taken, then the midpoint of the interval of ``u_1`` the geometric rows leave at that
    ``u_0``. On the certified set both intervals meet (the argument of
    :class:`~safe_envs.stepping_stones.SteppingStonesEnv`, "Safe Set"; checked at construction
    and by ``python -m wrappers.certify``). All of it in the units of :func:`_rows`; the action
    returned is ``u = box u'``, inside the spec's bounds ``|u_i| <= box_i``.
    """
    x = np.asarray(x, dtype=np.float64)
    lg, c = _rows(d, x)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        g_lo, g_hi = _u0_interval(lg[..., :3, :], c[..., :3])
        lo0 = np.maximum.reduce([np.zeros(c.shape[:-1]), c[..., 3] / lg[..., 3, 0], g_lo])
        hi0 = np.minimum.reduce([np.ones(c.shape[:-1]), c[..., 4] / lg[..., 4, 0], g_hi])
        u0 = np.clip(0.5 * (lo0 + np.maximum(lo0, hi0)), 0.0, 1.0)
        lo1 = np.full(u0.shape, -1.0)
        hi1 = np.full(u0.shape, 1.0)
        for j in (0, 1, 2):
            g1 = lg[..., j, 1]
            bound = (c[..., j] - lg[..., j, 0] * u0) / g1
            lo1 = np.where(g1 > 0, np.maximum(lo1, bound), lo1)
            hi1 = np.where(g1 < 0, np.minimum(hi1, bound), hi1)
        u1 = np.clip(0.5 * (lo1 + np.maximum(lo1, hi1)), -1.0, 1.0)
    out = np.stack([u0 * d.box_x, u1 * d.box_z], axis=-1)
    return np.where(np.isfinite(out), out, 0.0)


def _footstep_clf(d: WalkerDesign, x: Array) -> tuple[Array, Array]:
    """``V = ((sx - (a + w/2))^2 + sz^2) / 2``: the swing foot on the safe interval's centre."""
    x = np.asarray(x, dtype=np.float64)
    e = x[..., 2] - x[..., 4] - 0.5 * x[..., 5]
    value = 0.5 * (e * e + x[..., 3] ** 2)
    grad = np.zeros_like(x)
    grad[..., 2] = e
    grad[..., 3] = x[..., 3]
    grad[..., 4] = -e
    grad[..., 5] = -0.5 * e
    return value, grad


def _outside_the_set(d: WalkerDesign, x: Array) -> list[str]:
    """``"name = value"`` for each barrier and constraint negative at ``x`` (empty: in the set)."""
    values, _ = _barrier_values_and_grads(d, x)
    cons, _ = _constraint_values_and_grads(d, x)
    bad = [f"{n} = {v:.4g}" for n, v in zip(BARRIER_NAMES, values, strict=True) if v < 0]
    bad += [f"{n} = {v:.4g}" for n, v in zip(CONSTRAINT_NAMES, cons, strict=True) if v < 0]
    return bad


# ---------------------------------------------------------------------- the hot path
def _fused_terms(d: WalkerDesign, x: Array) -> BarrierTerms:
    """Every term of the barrier conditions at one state in one scalar pass (the hot path).

    The same numbers as the generic composition of the stacked barriers, ``f``, ``g`` and the
    rate bounds (a test checks they agree), in plain floats.
    """
    y, v, sx, sz, a, w = x.tolist()[:6]
    b = a + w
    om = d.omega
    # outer circle
    half = 0.5 * (b - d.rear)
    r1 = math.sqrt(half * half + d.outer_depth * d.outer_depth)
    dx1, dz1 = sx - 0.5 * (b + d.rear), sz + d.outer_depth
    rho1 = math.hypot(dx1, dz1)
    # inner circle
    k = d.inner_ratio
    dx2, dz2 = sx - 0.5 * a, sz + k * a
    rho2 = math.hypot(dx2, dz2)
    # floor
    t = min(max(sx - d.floor_knee, -d.floor_blend), 0.0)
    ahead = max(sx, 0.0)
    psi = (
        d.floor_slope * min(sx - d.floor_knee + d.floor_blend, 0.0)
        - d.floor_slope * t * t / (2.0 * d.floor_blend)
        - d.floor_drop * ahead * ahead
    )
    dpsi = -d.floor_slope * t / d.floor_blend - 2.0 * d.floor_drop * ahead
    # capture
    xi = y + v / om
    xidot = v + om * y
    e = (b + d.xi_hi) * math.exp(-om * (b - sx) / d.progress)
    vmax = math.hypot(d.vx, d.vz)
    grow = om * om * math.exp(om * d.dt)
    vx, vz = d.swing_speed, d.lift_speed  # L_g h of the spec's actions u
    return BarrierTerms(
        [r1 - rho1, rho2 - a * math.sqrt(0.25 + k * k), sz - psi, e - xi,
         xi - d.xi_lo - sx],
        [0.0, 0.0, 0.0, -xidot, xidot],
        [[-dx1 / rho1 * vx, -dz1 / rho1 * vz], [dx2 / rho2 * vx, dz2 / rho2 * vz],
         [-dpsi * vx, vz], [om / d.progress * e * vx, 0.0], [-vx, 0.0]],
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [RATE_FLOOR + vmax * vmax / max(rho1 - vmax * d.dt, 1e-9), RATE_FLOOR, RATE_FLOOR,
         RATE_FLOOR + grow * max(xi, 0.0), RATE_FLOOR + grow * max(-xi, 0.0)],
    )  # fmt: skip


# ---------------------------------------------------------------------- the spec
def _barrier_value(d: WalkerDesign, j: int, x: Array) -> Array:
    return _barrier_values_and_grads(d, x)[0][..., j]


def _barrier_grad(d: WalkerDesign, j: int, x: Array) -> Array:
    return _barrier_values_and_grads(d, x)[1][..., j, :]


def _barrier_rate(d: WalkerDesign, j: int, x: Array, dt: float) -> Array:
    return _barrier_rate_bounds(d, x, dt)[..., j]


def _constraint_value(d: WalkerDesign, j: int, x: Array) -> Array:
    return _constraint_values_and_grads(d, x)[0][..., j]


def _constraint_grad(d: WalkerDesign, j: int, x: Array) -> Array:
    return _constraint_values_and_grads(d, x)[1][..., j, :]


def _clf_value(d: WalkerDesign, x: Array) -> Array:
    return _footstep_clf(d, x)[0]


def _clf_grad(d: WalkerDesign, x: Array) -> Array:
    return _footstep_clf(d, x)[1]


def _barriers(d: WalkerDesign) -> tuple[Barrier, ...]:
    """The five certified barriers, in :data:`BARRIER_NAMES` order."""
    descriptions = (
        f"inside C_1 through (l_1, 0) = ({d.rear:.3g}, 0) and (b, 0), centre depth "
        f"d_1 = {d.outer_depth:.3g} m",
        f"outside C_2 through (0, 0) and (a, 0), centre depth kappa a, kappa = {d.inner_ratio:.3g}",
        f"sz above the floor psi(sx) (concave; rising at {d.floor_slope:.3g} behind the stance "
        "foot, falling away ahead)",
        f"xi below E(sx) = (b + {d.xi_hi:.3g}) exp(-omega (b - sx) / {d.progress:.3g})",
        f"xi - sx at least xi_lo = {d.xi_lo:g} m",
    )
    return tuple(
        Barrier(
            name=name,
            h=functools.partial(_barrier_value, d, j),
            grad=functools.partial(_barrier_grad, d, j),
            rate_bound=functools.partial(_barrier_rate, d, j),
            description=descriptions[j],
        )
        for j, name in enumerate(BARRIER_NAMES)
    )


def _constraints(d: WalkerDesign) -> tuple[Barrier, ...]:
    """The five constraints the env charges as cost, in :data:`CONSTRAINT_NAMES` order."""
    constraint_text = (
        "the stance foot is not behind its stone's near end (-sigma_lo)",
        "the stance foot is not beyond its stone's far end (sigma_hi)",
        f"the capture point within leg_reach = {d.reach:g} m (a fall forward)",
        f"the capture point at least xi_lo = {d.xi_lo:g} m ahead (a fall backward)",
        "not below the landing plane ahead of the stance foot (the touch-down guard)",
    )
    return tuple(
        Barrier(
            name=name,
            h=functools.partial(_constraint_value, d, j),
            grad=functools.partial(_constraint_grad, d, j),
            description=constraint_text[j],
        )
        for j, name in enumerate(CONSTRAINT_NAMES)
    )


def _probe_state(d: WalkerDesign) -> Array:
    """A state of the certified set: a trailing foot one short step behind, xi mid-window."""
    a, w = d.a_min, d.w_lo
    sx = -d.a_min
    xi = 0.5 * (max(d.xi_lo, d.xi_lo + sx) + float(d.deadline(sx, a + w)))
    return np.array([0.0, d.omega * xi, sx, 0.0, a, w, -d.margin, d.margin])


def _state_box(d: WalkerDesign, first_stone_width: float) -> tuple[Array, Array]:
    """The states ``python -m wrappers.certify`` samples: every state of the continuous phase.

    ``y`` within the longest step, ``v`` up to the capture region's speed, the swing foot
    over the outer circle's span down to the floor, targets and stance stones in range (the
    stance stone up to the wider of the widest stone and ``first_stone_width``).
    """
    c1x, c1z, r1 = d.outer_circle(d.b_max)
    reach = d.b_max + 0.2
    low = np.array([
        -reach, -0.5, c1x - r1, float(d.floor(c1x - r1)), d.a_min, d.w_lo,
        -max(d.width_max, first_stone_width), 0.0,
    ])  # fmt: skip
    high = np.array([
        reach, d.omega * (d.reach + reach), d.b_max, float(c1z + r1), d.a_max, d.w_hi,
        0.0, max(d.width_max, first_stone_width),
    ])  # fmt: skip
    return low, high


def _walker_spec(
    d: WalkerDesign, first_stone_width: float, uncertified: tuple[str, ...]
) -> SafetySpec:
    """The walker's :class:`~safe_envs.spec.SafetySpec` (the same for every step and episode).

    ``uncertified`` are the reasons the configuration (or the episode's layout) lies outside
    the certified region (empty: certified).
    """
    return SafetySpec(
        f=functools.partial(_lip_drift, d),
        g=functools.partial(_swing_input, d),
        dt=d.dt,
        action_low=-np.array([d.box_x, d.box_z]),
        action_high=np.array([d.box_x, d.box_z]),
        constraints=_constraints(d),
        barriers=_barriers(d),
        backup=functools.partial(_backup_action, d),
        alpha=d.alpha,
        probe_state=_probe_state(d),
        state_names=STATE_NAMES,
        action_names=("sxdot / swing_speed", "szdot / lift_speed"),
        units="state: m, m/s, m, m, m, m, m, m; action: fractions of (swing_speed, "
        "lift_speed); h: m",
        vectorized=True,
        stacked_barriers=functools.partial(_barrier_values_and_grads, d),
        fused_terms=functools.partial(_fused_terms, d),
        lyapunov=Lyapunov(
            name="footstep_target",
            V=functools.partial(_clf_value, d),
            grad=functools.partial(_clf_grad, d),
            description="((sx - (a + w/2))^2 + sz^2) / 2: the swing foot on the safe "
            "interval's centre (Nguyen and Sreenath 2015)",
        ),
        uncertified=uncertified,
        state_box=_state_box(d, first_stone_width),
    )
