"""AdaptiveCruise's physics: the ego's RK4 with its stop, the lead's exact motion, ``f`` and ``g``.

The model of Ames et al. (2014), chapter 9.3.5; state ``x = (v, v_lead, D)``::

    m vdot      = F - F_r(v),   F_r(v) = f0 + f1 v + f2 v^2,   F = u c m g
    vdot_lead   = a_lead(t)
    Ddot        = v_lead - v

Speeds never go negative: braking stops a car, it does not reverse it. The compiled
kernels (numba, no fast-math) run the IEEE operations of their plain Python forms
(``.py_func``), so the single env and the native vector env compute the same numbers.
"""

from __future__ import annotations

import numba
import numpy as np

from safe_envs.cruise.params import (
    _COMPILED_MIN,
    LEAD_SPEED_CAP,
    CruiseDesign,
    _Plant,
    rk4_substeps,
)
from safe_envs.spec import Array

__all__ = [
    "advance_cars",
    "cruise_drift",
    "cruise_input_matrix",
    "integrate_ego",
    "integrate_lead",
]


@numba.njit(cache=True, nogil=True)
def _rk4_step(v: float, h: float, c0: float, c1: float, c2: float) -> tuple[float, float]:
    """One RK4 step of ``vdot = c0 + c1 v + c2 v^2``, ``sdot = v``: ``(v(h), s(h))``.

    ``c0 = (F - f0) / m``, ``c1 = -f1 / m``, ``c2 = -f2 / m`` (``m vdot = F - F_r(v)``).
    The distance is RK4's for ``sdot = v``: ``h (v + 2 v_2 + 2 v_3 + v_4) / 6`` with the
    stage speeds ``v_2 = v + h k_1 / 2``, ... is ``h v + h^2 (k_1 + k_2 + k_3) / 6``.
    """
    half = 0.5 * h
    k1 = c0 + v * (c1 + c2 * v)
    y = v + half * k1
    k2 = c0 + y * (c1 + c2 * y)
    y = v + half * k2
    k3 = c0 + y * (c1 + c2 * y)
    y = v + h * k3
    k4 = c0 + y * (c1 + c2 * y)
    k23 = k2 + k3
    return v + h / 6.0 * (k1 + 2.0 * k23 + k4), h * v + h * h / 6.0 * (k1 + k23)


@numba.njit(cache=True, nogil=True)
def _integrate_ego(
    v: float, force: float, h: float, n: int, f0: float, mass: float, c1: float, c2: float
) -> tuple[float, float]:
    """``n`` RK4 sub-steps of ``h`` from speed ``v`` under ``force``: ``(speed, distance)``.

    A sub-step that would end below zero speed is replaced by the stop (located by
    bisection of the sub-step's length); a stopped car stays stopped while ``F <= f0``.
    Compiled (numba, no fast-math: the IEEE operations of the plain Python function,
    ``_integrate_ego.py_func``, bit for bit; a test checks it).
    """
    c0 = (force - f0) / mass
    held = force <= f0  # a stopped car cannot move
    travelled = 0.0
    for _ in range(n):
        if v <= 0.0 and held:
            return 0.0, travelled
        v_new, ds = _rk4_step(v, h, c0, c1, c2)
        if v_new < 0.0:
            lo, hi = 0.0, h  # locate the stop: v(lo) > 0 >= v(hi)
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                if _rk4_step(v, mid, c0, c1, c2)[0] > 0.0:
                    lo = mid
                else:
                    hi = mid
            travelled += _rk4_step(v, hi, c0, c1, c2)[1]
            v = 0.0
            continue
        v, travelled = v_new, travelled + ds
    return v, travelled


@numba.njit(cache=True, nogil=True)
def _integrate_egos(
    v: Array, force: Array, h: float, n: int, f0: float, mass: float, c1: float, c2: float
) -> tuple[Array, Array]:
    """:func:`_integrate_ego` for every car of a batch: ``(speeds, distances)``.

    The sub-steps run car after car inside each sub-step (independent cars: the loop
    vectorises, two cars per iteration), with :func:`_integrate_ego`'s operations, so the
    same numbers to the bit (tested); a car whose speed reached
    zero on some sub-step is integrated again by :func:`_integrate_ego` itself (the
    stop's bisection), and a stopped car held by ``F <= f0`` stays put, as there. One
    function: the vector env's hot kernel, its unrolled loop is one pass over the batch.
    """
    cars = v.shape[0]
    speed = v.copy()
    travelled = np.zeros(cars)
    lowest = np.full(cars, np.inf)
    c0 = np.empty(cars)
    for i in range(cars):
        c0[i] = (force[i] - f0) / mass
    half, sixth, sq6 = 0.5 * h, h / 6.0, h * h / 6.0
    # Each car's sub-step is one long chain of dependent operations, so the loop is bound
    # by their latency: it steps two cars, i and j = i + m, per iteration, their operations
    # interleaved (two independent chains, each vectorised; about 1.4x faster than one),
    # then the last car of an odd batch.
    m = cars // 2
    for _ in range(n):
        for i in range(m):  # _rk4_step, written out so that the loop vectorises
            j = i + m
            s, c, r, e = speed[i], c0[i], speed[j], c0[j]
            k1 = c + s * (c1 + c2 * s)
            q1 = e + r * (c1 + c2 * r)
            y = s + half * k1
            z = r + half * q1
            k2 = c + y * (c1 + c2 * y)
            q2 = e + z * (c1 + c2 * z)
            y = s + half * k2
            z = r + half * q2
            k3 = c + y * (c1 + c2 * y)
            q3 = e + z * (c1 + c2 * z)
            y = s + h * k3
            z = r + h * q3
            k4 = c + y * (c1 + c2 * y)
            q4 = e + z * (c1 + c2 * z)
            k23 = k2 + k3
            q23 = q2 + q3
            s_new = s + sixth * (k1 + 2.0 * k23 + k4)
            r_new = r + sixth * (q1 + 2.0 * q23 + q4)
            travelled[i] = travelled[i] + (h * s + sq6 * (k1 + k23))
            travelled[j] = travelled[j] + (h * r + sq6 * (q1 + q23))
            speed[i], speed[j] = s_new, r_new
            lowest[i] = min(lowest[i], s_new)
            lowest[j] = min(lowest[j], r_new)
        if cars % 2:
            i = cars - 1
            s_new, ds = _rk4_step(speed[i], h, c0[i], c1, c2)
            travelled[i] = travelled[i] + ds
            speed[i] = s_new
            lowest[i] = min(lowest[i], s_new)
    for i in range(cars):
        if v[i] <= 0.0 and force[i] <= f0:
            speed[i], travelled[i] = 0.0, 0.0
        elif lowest[i] <= 0.0:
            speed[i], travelled[i] = _integrate_ego(v[i], force[i], h, n, f0, mass, c1, c2)
    return speed, travelled


@numba.njit(cache=True, nogil=True)
def _lead_motion(
    v_l: float, command: float, a_max: float, b_max: float, dt: float, dt2: float
) -> tuple[float, float, float]:
    """The lead over one period: ``(acceleration, speed, distance)`` from its ``command``.

    The command is clamped to ``[-b_max, a_max]`` and held; a lead that would pass
    ``LEAD_SPEED_CAP`` reaches it exactly at the period's end, one that would reverse
    stops exactly there (the exact motion in both cases). :func:`advance_cars` (the
    single env's step) runs the plain Python form (``_lead_motion.py_func``), the vector
    env's ``_step_cars`` the compiled one: the same IEEE operations.
    """
    a_l = min(a_max, max(-b_max, command))
    if v_l + a_l * dt > LEAD_SPEED_CAP:  # reach the cap exactly at the period's end
        return (LEAD_SPEED_CAP - v_l) / dt, LEAD_SPEED_CAP, 0.5 * (v_l + LEAD_SPEED_CAP) * dt
    if v_l + a_l * dt < 0.0:  # stop exactly at the period's end
        return -v_l / dt, 0.0, 0.5 * v_l * dt
    return a_l, v_l + a_l * dt, v_l * dt + 0.5 * a_l * dt2


def integrate_ego(d: CruiseDesign, v: float, force: float, duration: float) -> tuple[float, float]:
    """Ego speed and distance travelled after holding ``force`` for ``duration``.

    RK4 over ``max(10, ceil(duration / 0.01 s))`` sub-steps (:func:`_rk4_step`); a
    sub-step that would end below zero speed is replaced by the stop, located by
    bisection, and a stopped car whose force cannot move it (``F <= f0``) stays put.
    """
    n = d.substeps
    if duration != d.dt:
        n = rk4_substeps(duration)
    p = d.plant
    return _integrate_ego(float(v), float(force), duration / n, n, p.f0, p.mass, d.c1, d.c2)


def integrate_lead(v_lead: float, accel: float, duration: float) -> tuple[float, float]:
    """Exact lead speed and distance under constant ``accel``, stopping at zero speed."""
    if accel < 0.0 and v_lead + accel * duration < 0.0:
        return 0.0, v_lead * v_lead / (-2.0 * accel)
    return v_lead + accel * duration, v_lead * duration + 0.5 * accel * duration**2


def advance_cars(
    d: CruiseDesign, x: tuple[float, float, float], u: float, command: float
) -> tuple[float, float, float, float, float]:
    """One control period of both cars from ``x = (v, v_lead, D)``, plain floats.

    ``u`` is the clipped action (the force is ``u c m g``, held), ``command`` the lead
    profile's acceleration (clamped to its limits, :func:`_lead_motion`). Returns the next
    ``(v, v_lead, D)``, the lead's applied acceleration and the ego's distance travelled.
    """
    v, v_l, gap = x
    p = d.plant
    a_l, vl_new, lead_dist = _lead_motion.py_func(
        v_l, command, p.lead_max_accel, p.lead_max_brake, d.dt, d.dt2
    )
    v_new, ego_dist = _integrate_ego(
        v, u * d.force_scale, d.h, d.substeps, p.f0, p.mass, d.c1, d.c2
    )
    return v_new, vl_new, gap + lead_dist - ego_dist, a_l, ego_dist


def cruise_drift(p: _Plant, x: Array) -> Array:
    """The spec's ``f(x) = (-F_r(v) / m, 0, v_lead - v)`` (compiled for large batches)."""
    if isinstance(x, np.ndarray) and x.ndim == 2 and x.shape[0] > _COMPILED_MIN:
        x = np.ascontiguousarray(x, dtype=np.float64)
        return _drift_rows(x, p.f0, p.f1, p.f2, p.mass)
    v, vl = x[..., 0], x[..., 1]
    return np.stack([-p.resistance(v) / p.mass, np.zeros_like(v), vl - v], axis=-1)


def cruise_input_matrix(d: CruiseDesign, x: Array) -> Array:
    """The spec's ``g(x)``: ``c m g / m`` on the ego's speed (the force per action unit)."""
    out = np.zeros(np.shape(x)[:-1] + (3, 1))
    out[..., 0, 0] = d.force_scale / d.plant.mass
    return out


@numba.njit(cache=True, nogil=True)
def _drift_rows(x: Array, f0: float, f1: float, f2: float, mass: float) -> Array:
    """:func:`cruise_drift` for states of shape ``(N, 3)`` (the same operations)."""
    out = np.empty((x.shape[0], 3))
    for i in range(x.shape[0]):
        v = x[i, 0]
        out[i, 0] = -(f0 + f1 * v + f2 * v * v) / mass
        out[i, 1] = 0.0
        out[i, 2] = x[i, 1] - v
    return out
