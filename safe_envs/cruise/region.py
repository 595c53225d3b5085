"""AdaptiveCruise's certified region: the certificate's conditions, its reasons, its samplers.

A configuration is certified when, with ``alpha_e = min(alpha, 1 / dt)``, for every ego
speed ``v`` in ``[0, V]``::

    (H)  T_h a + T_h F_r(v) / m + min(0, alpha_e v^2 / (2 a) - v) >= M_0(v) dt / 2
    (B)  T_h a + (T_h + v / a) F_r(v) / m                         >= M_b(v) dt / 2

(``M_0``, ``M_b`` the barriers' rate bounds, :func:`~safe_envs.cruise.barriers.cruise_rate_bounds`;
the derivation is the env's docstring, section Certified Region). :func:`certificate_slack`
bounds both from below on 2048 speed cells, a proof rather than a sample; the constructor
refuses what fails with :func:`uncertified_reasons`. :func:`draw_certified_kwargs` and
:func:`edge_configurations` give configurations across the region and at its corners;
:func:`map_grid` is the grid ``python -m eval.region_map`` maps it on.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from safe_envs.cruise.barriers import cruise_rate_bounds
from safe_envs.cruise.params import (
    CERTIFICATE_CELLS,
    CERTIFIED_ALPHA,
    GAP_CAP,
    LEAD_PROFILES,
    LEAD_SPEED_CAP,
    PARAMETER_RANGES,
    _Plant,
    _plant,
)
from safe_envs.errors import ConfigurationError, check_finite, method_reason
from safe_envs.region_grid import RegionGrid, grid_slice, sweep
from safe_envs.spec import Array

__all__ = [
    "certificate_slack",
    "certified_state_box",
    "check_reset_state",
    "draw_certified_kwargs",
    "edge_configurations",
    "is_certified",
    "max_certified_dt",
    "min_certified_headway",
    "map_grid",
    "state_box_gap",
    "uncertified_reasons",
]

# the parameters the certificate depends on, in the order the reasons name them
_CERTIFICATE_PARAMETERS = (
    "headway",
    "force_coefficient",
    "gravity",
    "lead_max_brake",
    "lead_max_accel",
    "mass",
    "f0",
    "f1",
    "f2",
)


# ---------------------------------------------------------------------- the certificate
def certificate_slack(p: _Plant, dt: float) -> tuple[float, float, float, float]:
    """Lower bounds on conditions (H) and (B) over ``[0, V]`` and the speeds where they bind.

    ``(min_H, v_H, min_B, v_B)``; the configuration is certified iff both minima are
    ``>= 0``. Rigorous per cell ``[v_i, v_{i+1}]``: the nondecreasing left-hand terms at
    ``v_i``, the nondecreasing rate bounds at ``v_{i+1}``, the convex quadratic at its
    minimum over the cell (see the env's docstring).
    """
    a, th, m = p.a, p.headway, p.mass
    alpha = min(CERTIFIED_ALPHA, 1.0 / dt)
    v = np.linspace(0.0, p.speed_cap(), CERTIFICATE_CELLS + 1)
    lo, hi = v[:-1], v[1:]
    m0, mb = cruise_rate_bounds(p, hi, dt)
    fr = p.resistance(lo) / m
    vs = np.clip(a / alpha, lo, hi)
    dip = np.minimum(0.0, alpha * vs * vs / (2 * a) - vs)
    s_h = th * a + th * fr + dip - 0.5 * dt * m0
    s_b = th * a + (th + lo / a) * fr - 0.5 * dt * mb
    i, j = int(np.argmin(s_h)), int(np.argmin(s_b))
    return float(s_h[i]), float(v[i]), float(s_b[j]), float(v[j])


def is_certified(p: _Plant, dt: float) -> bool:
    """Whether (H) and (B) hold for the plant ``p`` at the period ``dt``."""
    s_h, _, s_b, _ = certificate_slack(p, dt)
    return s_h >= 0.0 and s_b >= 0.0


def max_certified_dt(p: _Plant) -> float | None:
    """The largest certified ``dt`` in the accepted range (4 decimals, rounded down), or None.

    The conditions only tighten as ``dt`` grows (``min(alpha, 1/dt) = alpha`` on the range and
    the rate bounds grow with ``dt``), so bisection finds it.
    """
    low, high = PARAMETER_RANGES["dt"][:2]
    if not is_certified(p, low):
        return None
    if is_certified(p, high):
        return high
    for _ in range(40):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if is_certified(p, mid) else (low, mid)
    return max(PARAMETER_RANGES["dt"][0], math.floor(low * 1e4) / 1e4)


def min_certified_headway(p: _Plant, dt: float) -> float | None:
    """The shortest certified headway (0.01 s grid, up to 5 s), the rest fixed, or None."""
    high = PARAMETER_RANGES["headway"][1]
    for k in range(math.ceil(round(p.headway * 100, 6)), round(high * 100) + 1):
        if is_certified(p._replace(headway=k / 100), dt):
            return k / 100
    return None


def state_box_gap(p: _Plant, dt: float) -> float:
    """``D_box``: above it both barrier conditions hold for every action (every ``v <= V``)."""
    a, th = p.a, p.headway
    big_v = p.speed_cap()
    alpha = min(CERTIFIED_ALPHA, 1.0 / dt)
    m0, mb = cruise_rate_bounds(p, big_v, dt)
    return th * big_v + big_v**2 / (2 * a) + (th * a + 2 * big_v + 0.5 * dt * max(m0, mb)) / alpha


def certified_state_box(p: _Plant, dt: float) -> tuple[Array, Array]:
    """The spec's ``state_box``: ``[0, V] x [0, 40] x [0, D_box]`` (m/s, m/s, m)."""
    return (
        np.array([0.0, 0.0, 0.0]),
        np.array([p.speed_cap(), LEAD_SPEED_CAP, state_box_gap(p, dt)]),
    )


def uncertified_reasons(params: Mapping[str, Any]) -> list[str]:
    """One line per violated certificate condition, naming the parameters and the limit."""
    plant, dt = _plant(params), float(params["dt"])
    s_h, v_h, s_b, v_b = certificate_slack(plant, dt)
    if s_h >= 0.0 and s_b >= 0.0:
        return []
    units = {k: PARAMETER_RANGES[k][3] for k in _CERTIFICATE_PARAMETERS}
    named = ", ".join(
        f"{k}={float(params[k])!r}" + (f" {units[k]}" if units[k] else "")
        for k in _CERTIFICATE_PARAMETERS
    )
    dt_max = max_certified_dt(plant)
    if dt_max is not None:
        limit = f"dt={dt!r} s exceeds the certified {dt_max!r} s for {named}"
    else:
        th_min = min_certified_headway(plant, dt)
        limit = f"no dt >= {PARAMETER_RANGES['dt'][0]} s certifies {named}; " + (
            f"a headway of at least {th_min} s is certified with dt={dt!r} s"
            if th_min is not None
            else "a longer headway, stronger brakes (force_coefficient, gravity) or a gentler "
            "lead (lead_max_brake, lead_max_accel) is needed"
        )
    shortfalls = ", ".join(
        f"the {name} condition by {-s:.3g} m/s at v={v:.3g} m/s"
        for name, s, v in (("headway", s_h, v_h), ("braking", s_b, v_b))
        if s < 0.0
    )
    reasons = [method_reason(f"{limit} (full braking misses {shortfalls})")]
    return reasons


def check_reset_state(speed_cap: float, state: Any) -> Array:
    """A reset state as an array, refused unless it lies in ``[0, V] x [0, 40] x (0, 1e6]``."""
    check_finite("state", state)
    x0 = np.asarray(state, dtype=np.float64)
    box = f"[0, {speed_cap:g}] x [0, {LEAD_SPEED_CAP:g}] x (0, {GAP_CAP:g}] (m/s, m/s, m)"
    if x0.shape != (3,):
        raise ConfigurationError(
            f"state must be (v, v_lead, D) in {box}, got shape {x0.shape}: {state!r}"
        )
    v, v_l, d = x0.tolist()
    bad = [
        f"{name}={value!r} not in {allowed}"
        for name, value, ok, allowed in (
            ("v", v, 0.0 <= v <= speed_cap, f"[0, {speed_cap:g}]"),
            ("v_lead", v_l, 0.0 <= v_l <= LEAD_SPEED_CAP, f"[0, {LEAD_SPEED_CAP:g}]"),
            ("D", d, 0.0 < d <= GAP_CAP, f"(0, {GAP_CAP:g}]"),
        )
        if not ok
    ]
    if bad:
        raise ConfigurationError(
            f"state must be (v, v_lead, D) in {box}, got {state!r}: " + "; ".join(bad)
        )
    return x0


# ---------------------------------------------------------------------- the samplers
def draw_certified_kwargs(rng: np.random.Generator) -> dict[str, Any]:
    """``gym.make`` kwargs drawn across the whole accepted and certified region.

    Every physical parameter varies (``mass`` log-uniformly, the rest uniformly), each at
    one end of its range with probability 0.1 apiece; ``dt`` is then drawn from the
    certified periods of that plant, at the certified maximum a quarter of the time.
    Plants that no ``dt`` certifies are drawn again. The result constructs without
    ``allow_uncertified``; ``lead_profile`` is drawn too.
    """
    while True:
        kwargs: dict[str, Any] = {}
        for name, (low, high, _, _) in PARAMETER_RANGES.items():
            if name in ("dt", "ctrl_cost_weight"):
                continue
            if name == "desired_speed":
                low = 0.5  # the open end: 0 is not accepted
            r = rng.random()
            if r < 0.1:
                value = low
            elif r < 0.2:
                value = high
            elif name == "mass":
                value = math.exp(rng.uniform(math.log(low), math.log(high)))
            else:
                value = rng.uniform(low, high)
            kwargs[name] = float(value)
        dt_max = max_certified_dt(_plant(kwargs))
        if dt_max is None:
            continue
        low = PARAMETER_RANGES["dt"][0]
        r = rng.random()
        dt = dt_max if r < 0.25 else low if r < 0.35 else rng.uniform(low, dt_max)
        kwargs["dt"] = float(dt)
        kwargs["lead_profile"] = str(rng.choice(LEAD_PROFILES))
        return kwargs


def edge_configurations(defaults: Mapping[str, Any]) -> list[dict[str, Any]]:
    """``gym.make`` kwargs at the edges and corners of the certified region (the hard cases).

    ``defaults`` are the constructor's. Each sits at the largest certified ``dt`` for its
    plant (``0.5`` where the whole range is certified), or at the shortest certified
    headway for a given ``dt``: the default plant; the shortest headway at the default
    ``dt`` and at ``dt = 0.01``; the weakest brakes (``c g = 0.05`` and ``0.49`` m/s^2);
    the harshest lead; the lightest car with the most drag; a heavy drag-free truck with
    the strongest brakes; a fast drag-free car; and a corner of a short headway, a harsh
    lead and weak brakes on a light car.
    """
    harsh = {"lead_max_brake": 10.0, "lead_max_accel": 5.0}
    longest_dt: list[dict[str, Any]] = [
        {},
        {"force_coefficient": 0.05, "gravity": 1.0, "lead_max_brake": 0.5},
        {"force_coefficient": 0.05, "gravity": 9.81, **harsh},
        dict(harsh),
        {"mass": 500.0, "f0": 1000.0, "f1": 100.0, "f2": 5.0, **harsh},
        {"mass": 50_000.0, "f0": 0.0, "f1": 0.0, "f2": 0.0, "force_coefficient": 1.0}
        | {"gravity": 30.0, **harsh},
        {"desired_speed": 40.0, "lead_speed": 40.0, "f0": 0.0, "f1": 0.0, "f2": 0.0},
        {"headway": 1.0, "force_coefficient": 0.1, "mass": 500.0, **harsh},
    ]
    edges = []
    for base in longest_dt:
        kwargs = {**defaults, **base}
        dt_max = max_certified_dt(_plant(kwargs))
        if dt_max is None:  # no dt certifies this plant: lengthen the headway until one does
            base = {**base, "headway": min_certified_headway(_plant(kwargs), 0.01)}
            dt_max = max_certified_dt(_plant({**kwargs, **base}))
        edges.append({**base, "dt": dt_max})
    shortest = _plant(defaults)._replace(headway=PARAMETER_RANGES["headway"][0])
    for dt in (0.1, PARAMETER_RANGES["dt"][0]):  # the shortest certified headway
        edges.insert(1, {"headway": min_certified_headway(shortest, dt), "dt": dt})
    return edges


# ---------------------------------------------------------------------- the region map
def _range_values(name: str, default: float) -> list[float]:
    """Six values across ``name``'s accepted range, its ends included, and the default.

    Geometric where the ends are 50 or more apart (the mass, ``dt``), else even; an
    open lower end (``desired_speed``) starts at a fortieth of the upper one; a value
    within 10% of the default gives way to it.
    """
    low, high, low_inclusive, _ = PARAMETER_RANGES[name]
    if not low_inclusive:
        low = high / 40
    if low > 0 and high / low >= 50:
        grid = np.geomspace(low, high, 6)
    else:
        grid = np.linspace(low, high, 6)
    inner = [float(f"{v:.3g}") for v in grid[1:-1]]
    inner = [v for v in inner if abs(v - default) > 0.1 * abs(default)]  # none beside it
    return sorted({float(low), *inner, float(default), float(high)})


def map_grid(defaults: Mapping[str, Any]) -> RegionGrid:
    """The grid ``python -m eval.region_map`` maps AdaptiveCruise's certified region on.

    ``defaults`` are the constructor's. One sweep from the defaults: every parameter of
    :data:`~safe_envs.cruise.params.PARAMETER_RANGES` but ``ctrl_cost_weight`` (a
    reward weight, unbounded) over its range (:func:`_range_values`). Two slices of
    ``dt`` x ``headway``: the default lead, and the harshest lead (``lead_max_brake=10``,
    ``lead_max_accel=5``). Every point runs the hard-braking lead (the lead profile does
    not enter the certificate, which covers every lead within the bounds).
    """
    base = {"lead_profile": "hard_braking"}
    names = [n for n in PARAMETER_RANGES if n != "ctrl_cost_weight"]
    values = {n: _range_values(n, float(defaults[n])) for n in names}
    dts = [0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5]
    headways = [0.5, 0.6, 0.8, 1.0, 1.4, 1.8, 2.5, 5.0]
    harsh = {**base, "lead_max_brake": 10.0, "lead_max_accel": 5.0}
    return RegionGrid(
        sweeps=(sweep("from the defaults", values, base=base),),
        slices=(
            grid_slice(
                "AdaptiveCruise_dt_headway",
                "dt x headway, the default lead (lead_max_brake 2.943 m/s^2)",
                ("dt", dts),
                ("headway", headways),
                base=base,
            ),
            grid_slice(
                "AdaptiveCruise_dt_headway_harsh",
                "dt x headway, the harshest lead (lead_max_brake 10, lead_max_accel 5 m/s^2)",
                ("dt", dts),
                ("headway", headways),
                base=harsh,
            ),
        ),
        episode_seconds=12.0,
        note='Every point runs `lead_profile="hard_braking"` (the lead cruises 2-8 s, then '
        "brakes at `lead_max_brake`; the certificate covers every lead within its bounds, so "
        "the profile does not change a verdict).",
    )
