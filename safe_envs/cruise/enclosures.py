r"""AdaptiveCruise's interval enclosures: its rows' terms, its flow and its barrier rates.

Over a box ``X`` of states ``(v, v_lead, D)`` the terms of :mod:`safe_envs.cruise.barriers`
are evaluated in outward-rounded interval arithmetic (:mod:`safe_envs.intervals`), the
same formulas as :func:`~safe_envs.cruise.barriers.barrier_terms_reference`, written
so that each variable enters as few times as the algebra allows (``v^2`` as a square,
not a product; ``w' (1 + w / b)`` as one product)::

    h_0 = D - T_h v,    h_b = h_0 - v^2 / (2 a) + v_l^2 / (2 b)
    L_f h_0 = (v_l - v) + T_h F_r(v) / m,   L_f h_b = (T_h + v / a) F_r(v) / m + (v_l - v)
    L_g h_0 = -T_h s,   L_g h_b = -(T_h + v / a) s                  (s = c m g / m)
    worst_0 = 0,        worst_b = min(v_l w_lo, v_l w_hi) / b
    M_0, M_b            the rate bounds at v (v_max = v + a dt)

The flow is ``(-F_r(v) / m + s u, w, v_l - v)``. With ``u``, ``w`` held and the
trajectory under a disturbance signal ``w'``, the barrier rates ``phi_j = grad h_j .
(f + g u + E w)`` change at::

    d/ds phi_0 = w' - vdot + T_h F_r'(v) vdot / m
    d/ds phi_b = -vdot^2 / a + (T_h + v / a) F_r'(v) vdot / m + w' (1 + w / b) - vdot

with ``vdot = -F_r(v) / m + s u`` and ``F_r'(v) = f1 + 2 f2 v``: what the declared rate
bounds ``M_j`` must bound from below (``d/ds phi_j >= -M_j``), which the prover checks
over each cell's one-period reach box.
"""

from __future__ import annotations

import functools

from safe_envs.cruise.params import CruiseDesign, _Plant
from safe_envs.enclosure import Enclosures, TermEnclosure
from safe_envs.intervals import Interval, stack

__all__ = [
    "cruise_enclosures",
    "cruise_flow",
    "cruise_rates",
    "cruise_terms",
    "plant_rates",
    "plant_terms",
    "plant_vdot",
]

#: the mass: the plant's constant, or an interval (a range of masses as a state dimension)
Mass = float | Interval


def _resistance(p: _Plant, v: Interval) -> Interval:
    """``F_r(v) = f0 + f1 v + f2 v^2``."""
    return p.f0 + p.f1 * v + p.f2 * v.sqr()


def _rate_bounds(p: _Plant, v: Interval, dt: float, m: Mass) -> tuple[Interval, Interval]:
    """``(M_0, M_b)`` over ``v`` (:func:`~safe_envs.cruise.barriers.cruise_rate_bounds`)."""
    a, b, th = p.a, p.b, p.headway
    v_max = v + Interval.point(a) * dt
    big_a = a + _resistance(p, v_max) / m
    big_b = Interval.point(max(p.lead_max_brake, p.lead_max_accel))
    dfr_a_m = (p.f1 + 2.0 * p.f2 * v_max) * big_a / m
    m0 = big_b + big_a + th * dfr_a_m
    mb = big_b + big_a + big_b.sqr() / b + big_a.sqr() / a + (v_max / a + th) * dfr_a_m
    return m0, mb


def plant_terms(p: _Plant, dt: float, scale: float, m: Mass, x: Interval) -> TermEnclosure:
    """The rows' terms over boxes ``x`` (``(v, v_lead, D)`` first), mass ``m``, ``s = scale``."""
    a, b, th = p.a, p.b, p.headway
    v, vl, gap = x[..., 0], x[..., 1], x[..., 2]
    fr_m = _resistance(p, v) / m
    h0 = gap - th * v
    hb = h0 - v.sqr() / (2.0 * a) + vl.sqr() / (2.0 * b)
    slope = th + v / a  # -(d h_b / d v)
    closing = vl - v
    drift = stack([closing + th * fr_m, slope * fr_m + closing])
    inputs = stack([-(Interval.point(th) * scale) + 0.0 * v, -(slope * scale)])
    gbl = vl / b
    worst_b = (gbl * -p.lead_max_brake).minimum(gbl * p.lead_max_accel)
    worst = stack([0.0 * v, worst_b])
    m0, mb = _rate_bounds(p, v, dt, m)
    return TermEnclosure(
        values=stack([h0, hb]),
        drift=drift,
        input=inputs[..., None],
        disturbance=worst,
        rate_bound=stack([m0, mb]),
    )


def plant_vdot(p: _Plant, scale: float, m: Mass, v: Interval, u: Interval) -> Interval:
    """``vdot = -F_r(v) / m + s u``."""
    return -(_resistance(p, v) / m) + scale * u


def plant_rates(
    p: _Plant, scale: float, m: Mass, x: Interval, u: Interval, w: Interval, w_signal: Interval
) -> Interval:
    """``d/ds phi_j`` of both barriers over ``x`` (module docstring), ``(N, 2)``."""
    a, b, th = p.a, p.b, p.headway
    v = x[..., 0]
    vdot = plant_vdot(p, scale, m, v, u[..., 0])
    dfr = p.f1 + 2.0 * p.f2 * v
    ws = w_signal[..., 0] + 0.0 * v
    rate0 = ws - vdot + th * dfr * vdot / m
    rate_b = -(vdot.sqr() / a) + (th + v / a) * dfr * vdot / m + ws * (1.0 + w[..., 0] / b) - vdot
    return stack([rate0, rate_b])


def cruise_terms(d: CruiseDesign, x: Interval) -> TermEnclosure:
    """Every term of the headway and braking rows over boxes ``x`` ``(N, 3)`` (module doc)."""
    return plant_terms(d.plant, d.dt, d.force_scale / d.plant.mass, d.plant.mass, x)


def cruise_flow(d: CruiseDesign, x: Interval, u: Interval, w: Interval) -> Interval:
    """``xdot = (-F_r(v) / m + s u, w, v_l - v)`` over ``x`` ``(N, 3)``, ``u`` ``(1,)``, ``w``."""
    p = d.plant
    v, vl = x[..., 0], x[..., 1]
    vdot = plant_vdot(p, d.force_scale / p.mass, p.mass, v, u[..., 0])
    return stack([vdot, 0.0 * v + w[..., 0], vl - v])


def cruise_rates(
    d: CruiseDesign, x: Interval, u: Interval, w: Interval, w_signal: Interval
) -> Interval:
    """``d/ds phi_j`` of both barriers over ``x`` ``(N, 3)`` (module docstring), ``(N, 2)``."""
    p = d.plant
    return plant_rates(p, d.force_scale / p.mass, p.mass, x, u, w, w_signal)


def cruise_enclosures(d: CruiseDesign) -> Enclosures:
    """The :class:`~safe_envs.enclosure.Enclosures` of design ``d`` (partials: they pickle)."""
    return Enclosures(
        terms=functools.partial(cruise_terms, d),
        flow=functools.partial(cruise_flow, d),
        rate=functools.partial(cruise_rates, d),
        description="interval forms of the rows' formulas (v^2 as a square), outward rounded",
    )
