r"""AdaptiveCruise over a range of masses: the mass as a fourth, constant state coordinate.

One proof then covers every mass of ``[m_lo, m_hi]``, not one draw. The state is
``x = (v, v_lead, D, m)`` with ``mdot = 0``; everything else is the env's model with
``m`` read from the state (the force per action unit is ``c m g``, so ``g`` is
``c g = a`` on the speed whatever the mass)::

    xdot = (-F_r(v) / m + a u,  w,  v_lead - v,  0)

The barriers are the env's headway and braking barriers (they do not depend on the
mass; their gradients have a zero in ``m``), their rate bounds the env's with ``m``
read from the state. Since ``m`` is constant along every trajectory, a proof over the
4-D box is a proof for each mass of the range at once: the barrier conditions, the
reach boxes and the rate bounds are those of the plant with that mass. The state box
is the env's at the range's heaviest mass (the largest speeds and gaps), which holds
the others' boxes.
"""

from __future__ import annotations

import functools

import numpy as np

from safe_envs.cruise.barriers import full_braking
from safe_envs.cruise.enclosures import plant_rates, plant_terms, plant_vdot
from safe_envs.cruise.params import CERTIFIED_ALPHA, LEAD_SPEED_CAP, CruiseDesign, _Plant
from safe_envs.cruise.region import state_box_gap
from safe_envs.enclosure import Enclosures, TermEnclosure
from safe_envs.intervals import Interval, stack
from safe_envs.spec import Array, Barrier, Disturbance, SafetySpec

__all__ = ["mass_range_spec"]


def _values(p: _Plant, x: Array) -> tuple[Array, Array]:
    v, vl, d = x[..., 0], x[..., 1], x[..., 2]
    h0 = d - p.headway * v
    return h0, h0 - v * v / (2 * p.a) + vl * vl / (2 * p.b)


def _h(p: _Plant, j: int, x: Array) -> Array:
    return _values(p, x)[j]


def _grad(p: _Plant, j: int, x: Array) -> Array:
    v, vl = x[..., 0], x[..., 1]
    zero, one = np.zeros_like(v), np.ones_like(v)
    if j == 0:
        return np.stack([zero - p.headway, zero, one, zero], axis=-1)
    return np.stack([-p.headway - v / p.a, vl / p.b, one, zero], axis=-1)


def _rate(p: _Plant, j: int, x: Array, dt: float) -> Array:
    v, m = x[..., 0], x[..., 3]
    v_max = v + p.a * dt
    big_a = p.a + p.resistance(v_max) / m
    big_b = max(p.lead_max_brake, p.lead_max_accel)
    dfr_a_m = (p.f1 + 2 * p.f2 * v_max) * big_a / m
    if j == 0:
        return big_b + big_a + p.headway * dfr_a_m
    return (
        big_b + big_a + big_b * big_b / p.b + big_a * big_a / p.a
        + (v_max / p.a + p.headway) * dfr_a_m
    )  # fmt: skip


def _f(p: _Plant, x: Array) -> Array:
    v, vl, m = x[..., 0], x[..., 1], x[..., 3]
    zero = np.zeros_like(v)
    return np.stack([-p.resistance(v) / m, zero, vl - v, zero], axis=-1)


def _g(p: _Plant, x: Array) -> Array:
    out = np.zeros(np.shape(x)[:-1] + (4, 1))
    out[..., 0, 0] = p.a
    return out


def _terms(p: _Plant, dt: float, x: Interval) -> TermEnclosure:
    t = plant_terms(p, dt, p.a, x[..., 3], x)
    zero = 0.0 * x[..., 0]
    return t._replace(input=stack([t.input[..., 0, 0] + zero, t.input[..., 1, 0]])[..., None])


def _flow(p: _Plant, x: Interval, u: Interval, w: Interval) -> Interval:
    v, vl, m = x[..., 0], x[..., 1], x[..., 3]
    zero = 0.0 * v
    return stack([plant_vdot(p, p.a, m, v, u[..., 0]), zero + w[..., 0], vl - v, zero])


def _rates(p: _Plant, x: Interval, u: Interval, w: Interval, w2: Interval) -> Interval:
    return plant_rates(p, p.a, x[..., 3], x, u, w, w2)


def mass_range_spec(d: CruiseDesign, low: float, high: float) -> SafetySpec:
    """The spec of design ``d`` over masses ``[low, high]`` (kg), the mass a state (module doc)."""
    heavy = d.plant._replace(mass=high)
    p = d.plant
    barriers = tuple(
        Barrier(
            name=name, h=functools.partial(_h, p, j), grad=functools.partial(_grad, p, j),
            rate_bound=functools.partial(_rate, p, j), description=f"the env's {name} barrier",
        )
        for j, name in enumerate(("headway", "braking"))
    )  # fmt: skip
    return SafetySpec(
        f=functools.partial(_f, p),
        g=functools.partial(_g, p),
        dt=d.dt,
        action_low=np.array([-1.0]),
        action_high=np.array([1.0]),
        constraints=barriers[:1],
        barriers=barriers,
        backup=full_braking,
        disturbance=Disturbance(
            matrix=np.array([[0.0], [1.0], [0.0], [0.0]]),
            low=np.array([-p.lead_max_brake]),
            high=np.array([p.lead_max_accel]),
        ),
        alpha=CERTIFIED_ALPHA,
        probe_state=np.array([d.desired_speed, d.lead_speed, 150.0, 0.5 * (low + high)]),
        state_names=("v", "v_lead", "D", "mass"),
        action_names=("F / (c m g)",),
        units="state: m/s, m/s, m, kg; action: fraction of c m g; h: m",
        vectorized=True,
        state_box=(
            np.array([0.0, 0.0, 0.0, low]),
            np.array([heavy.speed_cap(), LEAD_SPEED_CAP, state_box_gap(heavy, d.dt), high]),
        ),
        enclosures=Enclosures(
            terms=functools.partial(_terms, p, d.dt),
            flow=functools.partial(_flow, p),
            rate=functools.partial(_rates, p),
            description="the env's enclosures with the mass an interval coordinate",
        ),
    )
