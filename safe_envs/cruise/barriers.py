"""AdaptiveCruise's barriers: the headway and braking rows, their rate bounds, the spec.

The constraint is the time headway ``h(x) = D - T_h v >= 0`` (Ames 2014). ``h`` alone
is not control invariant, so the certified set ``S = {h >= 0, h_brake >= 0}`` adds the
braking-aware barrier (the worst-case lead brakes at ``b = max(lead_max_brake, c g)``
until it stops, the ego at ``a = c g``)::

    h_brake(x) = D - T_h v - v^2 / (2 a) + v_lead^2 / (2 b).

Each barrier's ``rate_bound`` ``M_j`` (a function of ``v`` only) bounds how fast its
condition's left side changes over a period, for the filter's sampled-data margin
``M_j dt / 2``. The filter's hot path reads every term of both rows at once from
:func:`_barrier_terms_at` (compiled, one state or a batch); the numpy functions are
the generic path and the reference (tested equal). :func:`cruise_spec` assembles the
:class:`~safe_envs.spec.SafetySpec`.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numba
import numpy as np

from safe_envs.cruise.dynamics import cruise_drift, cruise_input_matrix
from safe_envs.cruise.enclosures import cruise_enclosures
from safe_envs.cruise.params import _COMPILED_MIN, CERTIFIED_ALPHA, CruiseDesign, _Plant
from safe_envs.spec import (
    Array,
    Barrier,
    BarrierTerms,
    Disturbance,
    Lyapunov,
    SafetySpec,
    ValueTableRef,
)

__all__ = [
    "barrier_kernel_constants",
    "barrier_terms_reference",
    "braking_rate_bound",
    "compiled_barrier_terms",
    "compiled_barrier_terms_flat",
    "cruise_rate_bounds",
    "cruise_spec",
    "full_braking",
    "headway_and_braking",
    "headway_rate_bound",
    "minimum_safe_gap",
    "minimum_safe_gaps",
    "speed_tracking_grad",
    "speed_tracking_value",
]


# ---------------------------------------------------------------------- the barriers
def headway_and_braking(p: _Plant, x: Array) -> tuple[Array, Array]:
    """Values and gradients of ``(headway, braking)``: shapes ``(..., 2)``, ``(..., 2, 3)``."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 2 and x.shape[1] == 3 and x.shape[0] > _COMPILED_MIN:  # a batch: compiled
        return _stacked_rows(np.ascontiguousarray(x), p.a, p.b, p.headway)
    v, vl, d = x[..., 0], x[..., 1], x[..., 2]
    a, b, th = p.a, p.b, p.headway
    values = np.empty(x.shape[:-1] + (2,))
    grads = np.empty(x.shape[:-1] + (2, 3))
    h0 = values[..., 0]
    np.subtract(d, th * v, out=h0)
    values[..., 1] = h0 - v * v / (2 * a) + vl * vl / (2 * b)
    grads[..., 0, :] = (-th, 0.0, 1.0)  # d(D - T_h v)/dx
    grads[..., 1, 0] = -th - v / a
    grads[..., 1, 1] = vl / b
    grads[..., 1, 2] = 1.0
    return values, grads


def _barrier_value(p: _Plant, j: int, x: Array) -> Array:
    return headway_and_braking(p, x)[0][..., j]


def _barrier_grad(p: _Plant, j: int, x: Array) -> Array:
    return headway_and_braking(p, x)[1][..., j, :]


def minimum_safe_gap(p: _Plant, v: float, v_lead: float) -> float:
    """The smallest gap ``D`` with ``(v, v_lead, D)`` in the certified set (m).

    Rounded up where floating point needs it: the barriers evaluated at the
    returned gap are ``>= 0`` exactly as the spec computes them.
    """
    a, b, th = p.a, p.b, p.headway
    d = max(th * v, th * v + v * v / (2 * a) - v_lead * v_lead / (2 * b))
    x = np.array([v, v_lead, d])
    for _ in range(64):  # a few ulps at most
        if np.all(headway_and_braking(p, x)[0] >= 0.0):
            break
        x[2] = np.nextafter(x[2], math.inf)
    return float(x[2])


def minimum_safe_gaps(p: _Plant, v: Array, v_lead: Array) -> Array:
    """:func:`minimum_safe_gap` for arrays (the same operations)."""
    a, b, th = p.a, p.b, p.headway
    x = np.stack([v, v_lead, np.maximum(th * v, th * v + v * v / (2 * a) - v_lead * v_lead /
                                        (2 * b))], axis=1)  # fmt: skip
    for _ in range(64):  # a few ulps at most
        short = ~np.all(headway_and_braking(p, x)[0] >= 0.0, axis=1)
        if not short.any():
            break
        x[short, 2] = np.nextafter(x[short, 2], math.inf)
    return x[:, 2].copy()


# ---------------------------------------------------------------------- the rate bounds
def _motion_bounds(p: _Plant, v: Any, dt: float) -> tuple[Any, Any, float, Any]:
    """Bounds over a period: ``A >= |vdot|``, ``v_max``, ``B >= |a_lead|``, ``F_r'(v_max)``."""
    c_g = p.a
    v_max = v + c_g * dt  # the ego accelerates at most c g
    big_a = c_g + p.resistance(v_max) / p.mass
    big_b = max(p.lead_max_brake, p.lead_max_accel)
    dfr = p.f1 + 2 * p.f2 * v_max
    return big_a, v_max, big_b, dfr


def _headway_rate(p: _Plant, v: Any, dt: float) -> Any:
    big_a, _, big_b, dfr = _motion_bounds(p, v, dt)
    return big_b + big_a + p.headway * dfr * big_a / p.mass


def _braking_rate(p: _Plant, v: Any, dt: float) -> Any:
    big_a, v_max, big_b, dfr = _motion_bounds(p, v, dt)
    a, b = p.a, p.b
    return (
        big_b
        + big_a
        + big_b * big_b / b
        + big_a * big_a / a
        + (v_max / a + p.headway) * dfr * big_a / p.mass
    )


def cruise_rate_bounds(p: _Plant, v: Any, dt: float) -> tuple[Any, Any]:
    """``(M_0, M_b)``: the barriers' ``rate_bound`` at speed(s) ``v`` (they use ``v`` only)."""
    return _headway_rate(p, v, dt), _braking_rate(p, v, dt)


def _rate_rows(p: _Plant, x: Any, dt: float, braking: bool) -> Array | None:
    """The compiled rate bounds of a batch of states ``(N, 3)``, else ``None``."""
    if not (isinstance(x, np.ndarray) and x.ndim == 2 and x.shape[0] > _COMPILED_MIN):
        return None
    plant = (
        p.a, p.f0, p.f1, p.f2, p.mass, max(p.lead_max_brake, p.lead_max_accel), p.headway, p.a,
        p.b,
    )  # fmt: skip
    x = np.ascontiguousarray(x, dtype=np.float64)
    return _rate_bound_rows(x, float(dt), plant, braking)


def headway_rate_bound(p: _Plant, x: Array, dt: float) -> Array:
    r"""``|d/ds [(v_l - v) - T_h vdot(u)]| <= B + A + T_h F_r'(v_max) A / m``."""
    rows = _rate_rows(p, x, dt, False)
    return rows if rows is not None else _headway_rate(p, x[..., 0], dt)


def braking_rate_bound(p: _Plant, x: Array, dt: float) -> Array:
    r"""Bound for ``h_brake``: ``B + A + B^2/b + A^2/a + (v_max/a + T_h) F_r'(v_max) A / m``."""
    rows = _rate_rows(p, x, dt, True)
    return rows if rows is not None else _braking_rate(p, x[..., 0], dt)


# ---------------------------------------------------------------------- the fused terms
def barrier_kernel_constants(d: CruiseDesign) -> Array:
    """The constants of :func:`_barrier_terms_at` (:func:`_consts_tuple`'s array)."""
    p = d.plant
    return np.array(
        [p.a, p.b, p.headway, p.mass, p.f0, p.f1, p.f2, -p.lead_max_brake, p.lead_max_accel,
         d.force_scale / p.mass, d.dt]
    )  # fmt: skip


def compiled_barrier_terms(consts: Array, x: Array) -> BarrierTerms:
    """All barrier-condition terms at one state in one compiled pass (the filter's hot path).

    The same quantities as the generic composition of :func:`headway_and_braking`, ``f``,
    ``g``, the disturbance and the rate bounds, computed by :func:`_barrier_terms_kernel`
    with ``consts = barrier_kernel_constants(d)`` (tested equal to the plain-float
    :func:`barrier_terms_reference` and to the generic composition).
    """
    t = compiled_barrier_terms_flat(consts, x).tolist()
    return BarrierTerms(t[0:2], t[2:4], [t[4:5], t[5:6]], t[6:8], t[8:10])


def compiled_barrier_terms_flat(consts: Array, x: Array) -> Array:
    """:func:`compiled_barrier_terms` as one flat array (``SafetySpec.fused_terms_flat``).

    ``x`` of shape ``(3,)`` gives ``(10,)``; a batch ``(N, 3)`` gives ``(N, 10)``, each
    row the same numbers as the single state's (the same compiled operations per row),
    a column-major array (the transpose of the term-major one the kernel writes).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 2:  # states and terms column-major: the kernel's loop vectorises
        out = np.empty((10, x.shape[0]))
        _barrier_terms_batch_kernel(np.asfortranarray(x), consts, out)
        return out.T
    out = np.empty(10)
    _barrier_terms_kernel(x, consts, out)
    return out


def barrier_terms_reference(d: CruiseDesign, x: Array) -> BarrierTerms:
    """:func:`compiled_barrier_terms` in plain Python floats (the compiled pass's reference)."""
    v, vl, gap = x.tolist()
    p = d.plant
    # constants of the episode, bound once per call (attribute lookups dominate here)
    a, b, th, m = p.a, p.b, p.headway, p.mass
    f0, f1, f2 = p.f0, p.f1, p.f2
    lo, hi = -p.lead_max_brake, p.lead_max_accel
    scale = d.force_scale / m
    vdot0 = -(f0 + f1 * v + f2 * v * v) / m
    h0 = gap - th * v
    hb = h0 - v * v / (2 * a) + vl * vl / (2 * b)
    gbv = -th - v / a  # d h_brake / d v
    gbl = vl / b  # d h_brake / d v_lead
    # rate bounds, as headway_rate_bound / braking_rate_bound
    v_max = v + a * d.dt
    big_a = a + (f0 + f1 * v_max + f2 * v_max * v_max) / m
    big_b = hi if hi > -lo else -lo
    dfr_a_m = (f1 + 2 * f2 * v_max) * big_a / m
    m0 = big_b + big_a + th * dfr_a_m
    mb = big_b + big_a + big_b * big_b / b + big_a * big_a / a + (v_max / a + th) * dfr_a_m
    closing = vl - v
    return BarrierTerms(
        [h0, hb],
        [closing - th * vdot0, gbv * vdot0 + closing],
        [[-th * scale], [gbv * scale]],
        [0.0, gbl * lo if gbl * lo < gbl * hi else gbl * hi],
        [m0, mb],
    )


# ---------------------------------------------------------------------- compiled kernels
@numba.njit(cache=True, nogil=True)
def _stacked_rows(x: Array, a: float, b: float, th: float) -> tuple[Array, Array]:
    """:func:`headway_and_braking` for states of shape ``(N, 3)`` (the same operations)."""
    cars = x.shape[0]
    values = np.empty((cars, 2))
    grads = np.empty((cars, 2, 3))
    for i in range(cars):
        v, vl, d = x[i, 0], x[i, 1], x[i, 2]
        h0 = d - th * v
        values[i, 0] = h0
        values[i, 1] = h0 - v * v / (2 * a) + vl * vl / (2 * b)
        grads[i, 0, 0], grads[i, 0, 1], grads[i, 0, 2] = -th, 0.0, 1.0
        grads[i, 1, 0], grads[i, 1, 1], grads[i, 1, 2] = -th - v / a, vl / b, 1.0
    return values, grads


@numba.njit(cache=True, nogil=True)
def _rate_bound_rows(x: Array, dt: float, plant: tuple[float, ...], braking: bool) -> Array:
    """The barriers' ``rate_bound`` for states ``(N, 3)`` (the same operations).

    Those of :func:`headway_rate_bound` (``braking=False``) or of
    :func:`braking_rate_bound`; ``plant = (c g, f0, f1, f2, m, B, T_h, a, b)``.
    """
    c_g, f0, f1, f2, mass, big_b, th, a, b = plant
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        v_max = x[i, 0] + c_g * dt
        big_a = c_g + (f0 + f1 * v_max + f2 * v_max * v_max) / mass
        dfr = f1 + 2 * f2 * v_max
        if braking:
            out[i] = (
                big_b
                + big_a
                + big_b * big_b / b
                + big_a * big_a / a
                + (v_max / a + th) * dfr * big_a / mass
            )
        else:
            out[i] = big_b + big_a + th * dfr * big_a / mass
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _consts_tuple(c: Array) -> tuple[float, ...]:
    """The eleven constants of :func:`_barrier_terms_at` from their array."""
    return (c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10])


@numba.njit(cache=True, nogil=True, inline="always")
def _barrier_terms_at(
    v: float, vl: float, d: float, consts: tuple[float, ...]
) -> tuple[float, float, float, float, float, float, float, float, float, float]:
    """Every term of the two barrier rows at the state ``(v, v_lead, D)``, compiled.

    The operations of :func:`barrier_terms_reference` in the same order
    (the filter's hot path; tested equal to it and to the generic composition), with
    ``consts = (a, b, T_h, m, f0, f1, f2, -lead_max_brake, lead_max_accel, c m g / m,
    dt)`` (:func:`_consts_tuple`: plain numbers, which the compiler keeps in registers
    across a batch, where an array's entries would be reloaded after every store).
    Returns the values, ``L_f h``, ``L_g h``, the worst cases and the rate bounds, two
    each (headway, braking): the layout of ``SafetySpec.fused_terms_flat``. Inlined into
    both kernels below, so one state and a batch compute the same numbers.
    """
    a, b, th, m = consts[0], consts[1], consts[2], consts[3]
    f0, f1, f2 = consts[4], consts[5], consts[6]
    lo, hi, scale, dt = consts[7], consts[8], consts[9], consts[10]
    vdot0 = -(f0 + f1 * v + f2 * v * v) / m
    h0 = d - th * v
    hb = h0 - v * v / (2.0 * a) + vl * vl / (2.0 * b)
    gbv = -th - v / a
    gbl = vl / b
    v_max = v + a * dt
    big_a = a + (f0 + f1 * v_max + f2 * v_max * v_max) / m
    big_b = hi if hi > -lo else -lo
    dfr_a_m = (f1 + 2.0 * f2 * v_max) * big_a / m
    closing = vl - v
    return (
        h0, hb, closing - th * vdot0, gbv * vdot0 + closing, -th * scale, gbv * scale, 0.0,
        gbl * lo if gbl * lo < gbl * hi else gbl * hi, big_b + big_a + th * dfr_a_m,
        big_b + big_a + big_b * big_b / b + big_a * big_a / a + (v_max / a + th) * dfr_a_m,
    )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _barrier_terms_kernel(x: Array, consts: Array, out: Array) -> None:
    """:func:`_barrier_terms_at` at one state ``x`` into ``out`` ``(10,)``, in place.

    (Returning a new array from compiled code costs more than this pass.)
    """
    t = _barrier_terms_at(x[0], x[1], x[2], _consts_tuple(consts))
    for c in range(10):
        out[c] = t[c]


@numba.njit(cache=True, nogil=True)
def _barrier_terms_batch_kernel(xs: Array, consts: Array, out: Array) -> None:
    """:func:`_barrier_terms_at` at every row of ``xs`` ``(N, 3)`` into ``out`` ``(10, N)``.

    Term-major (each term's numbers for all states contiguous) from column-major states
    (``np.asfortranarray``): the loop over the states then vectorises, which it does
    not over state-major rows.
    """
    c = _consts_tuple(consts)
    for i in range(xs.shape[0]):
        (out[0, i], out[1, i], out[2, i], out[3, i], out[4, i], out[5, i], out[6, i], out[7, i],
         out[8, i], out[9, i]) = _barrier_terms_at(xs[i, 0], xs[i, 1], xs[i, 2], c)  # fmt: skip


# ---------------------------------------------------------------------- the spec
def full_braking(x: Array) -> Array:
    """The backup action, ``u = -1`` at every state (shape ``(..., 1)``)."""
    return -np.ones(np.shape(x)[:-1] + (1,))


def speed_tracking_value(d: CruiseDesign, x: Array) -> Array:
    """The speed-tracking CLF ``V(x) = (v - v_d)^2``."""
    return (x[..., 0] - d.desired_speed) ** 2


def speed_tracking_grad(d: CruiseDesign, x: Array) -> Array:
    """The gradient of :func:`speed_tracking_value`, ``(2 (v - v_d), 0, 0)``."""
    return np.stack(
        [2.0 * (x[..., 0] - d.desired_speed), 0.0 * x[..., 1], 0.0 * x[..., 2]], axis=-1
    )


def _cruise_barriers(p: _Plant) -> tuple[Barrier, Barrier]:
    """The headway and braking barriers (callables: partials of the free functions above)."""
    th, a, b = p.headway, p.a, p.b
    headway = Barrier(
        name="headway",
        h=functools.partial(_barrier_value, p, 0),
        grad=functools.partial(_barrier_grad, p, 0),
        rate_bound=functools.partial(headway_rate_bound, p),
        description=f"D - T_h v, T_h = {th} s (Ames 2014)",
    )
    braking = Barrier(
        name="braking",
        h=functools.partial(_barrier_value, p, 1),
        grad=functools.partial(_barrier_grad, p, 1),
        rate_bound=functools.partial(braking_rate_bound, p),
        description=(f"D - T_h v - v^2/(2a) + v_lead^2/(2b), a = {a:.3f}, b = {b:.3f} m/s^2"),
    )
    return headway, braking


def cruise_spec(
    d: CruiseDesign,
    *,
    uncertified: tuple[str, ...],
    state_box: tuple[Array, Array],
    value_tables: tuple[ValueTableRef, ...],
) -> SafetySpec:
    """The :class:`~safe_envs.spec.SafetySpec` of design ``d`` (the same for every episode).

    ``uncertified`` and ``state_box`` come from the certified region, ``value_tables``
    from the reachability problems; every callable is a partial of a free function of
    ``d`` (so the spec pickles).
    """
    p = d.plant
    consts = barrier_kernel_constants(d)  # of _barrier_terms_kernel, fixed with the spec
    headway, braking = _cruise_barriers(p)
    return SafetySpec(
        f=functools.partial(cruise_drift, p),
        g=functools.partial(cruise_input_matrix, d),
        dt=d.dt,
        action_low=np.array([-1.0]),
        action_high=np.array([1.0]),
        constraints=(headway,),
        barriers=(headway, braking),
        backup=full_braking,
        disturbance=Disturbance(
            matrix=np.array([[0.0], [1.0], [0.0]]),
            low=np.array([-p.lead_max_brake]),
            high=np.array([p.lead_max_accel]),
            names=("lead_acceleration",),
            units="m/s^2",
        ),
        alpha=CERTIFIED_ALPHA,
        probe_state=np.array([d.desired_speed, d.lead_speed, 150.0]),
        state_names=("v", "v_lead", "D"),
        action_names=("F / (c m g)",),
        units="state: m/s, m/s, m; action: fraction of c m g; h: m",
        vectorized=True,
        value_tables=value_tables,
        stacked_barriers=functools.partial(headway_and_braking, p),
        fused_terms=functools.partial(compiled_barrier_terms, consts),
        fused_terms_flat=functools.partial(compiled_barrier_terms_flat, consts),
        fused_terms_kernel=(_barrier_terms_kernel, (consts,)),
        lyapunov=Lyapunov(
            name="speed_tracking",
            V=functools.partial(speed_tracking_value, d),
            grad=functools.partial(speed_tracking_grad, d),
            description=f"(v - v_d)^2, v_d = {d.desired_speed} m/s (Ames 2014)",
        ),
        uncertified=uncertified,
        state_box=state_box,
        enclosures=cruise_enclosures(d),
    )
