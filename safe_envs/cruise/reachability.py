"""AdaptiveCruise's HJ reachability problem: the headway BRT (chapter eq. 9.47).

The problem's ``builder`` imports JAX and ``hj_reachability`` (offline work only);
the table it computes is shipped in ``safe_envs/data/hj`` and referenced by the spec.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

from safe_envs.cruise.params import ENV_ID, LEAD_SPEED_CAP
from safe_envs.reachability import ReachabilityProblem

__all__ = ["cruise_parameters", "cruise_problem"]


def cruise_parameters(env: Any) -> dict[str, Any]:
    """The parameters a cruise table depends on, from an :class:`AdaptiveCruiseEnv`."""
    base = getattr(env, "unwrapped", env)
    return {
        "mass": base.mass,
        "f0": base.f0,
        "f1": base.f1,
        "f2": base.f2,
        "force_coefficient": base.force_coefficient,
        "gravity": base.gravity,
        "headway": base.headway,
        "lead_max_brake": base.lead_max_brake,
        "lead_max_accel": base.lead_max_accel,
        "dt": base.dt,  # the control period the table's filters are certified for (at most)
    }


def cruise_problem(
    env: Any,
    shape: tuple[int, int, int] = (41, 41, 81),
    horizon: float = 15.0,
    v_max: float = 40.0,
    d_max: float = 250.0,
) -> ReachabilityProblem:
    """The headway BRT of AdaptiveCruise on ``[0, v_max]^2 x [0, d_max]`` (eq. 9.47).

    State ``(v, v_lead, D)``; the control is the ego force ``u in [-1, 1]``,
    the disturbance the lead's acceleration in ``[-lead_max_brake,
    lead_max_accel]``; target (unsafe) set ``D - T_h v < 0`` with ``l(x) = D -
    T_h v``; ``V = min(V, l)`` each step, so ``V(x) = max_u min_d min_t
    l(x(t))``, and ``{V >= 0}`` is the maximal robust control-invariant subset
    of the headway constraint (over the horizon). The dynamics keep the env's
    physics: speeds never go negative (a car that brakes stops) and the lead
    never exceeds its speed cap. JAX is imported by the problem's ``builder`` only.
    """
    p = cruise_parameters(env)

    return ReachabilityProblem(
        name="cruise_headway_brt",
        env_id=ENV_ID,
        params=p,
        lo=(0.0, 0.0, 0.0),
        hi=(v_max, v_max, d_max),
        shape=tuple(shape),
        periodic=(False, False, False),
        monotone=(-1, +1, +1),  # slower ego, faster lead, larger gap: never less safe
        state_names=("v", "v_lead", "D"),
        mode="brt",
        horizon=horizon,
        builder=functools.partial(_build_headway_brt, p),
    )


def _build_headway_brt(p: Mapping[str, Any]) -> tuple[Any, Any, Any]:
    """The headway BRT's ``(dynamics, l(states), None)`` for the parameters ``p`` (imports JAX)."""
    import jax.numpy as jnp
    from hj_reachability import dynamics, sets

    m, f0, f1, f2 = p["mass"], p["f0"], p["f1"], p["f2"]
    force = p["force_coefficient"] * p["mass"] * p["gravity"]
    brake, accel = p["lead_max_brake"], p["lead_max_accel"]

    class CruiseDynamics(dynamics.Dynamics):
        """``(v, v_lead, D)`` with stops at zero speed and the lead's speed cap."""

        def __init__(self) -> None:
            super().__init__(
                "max",
                "min",
                sets.Box(jnp.array([-1.0]), jnp.array([1.0])),
                sets.Box(jnp.array([-brake]), jnp.array([accel])),
            )

        def __call__(self, state: Any, control: Any, disturbance: Any, time: Any) -> Any:
            v, vl, d = state
            vdot = (control[0] * force - (f0 + f1 * v + f2 * v * v)) / m
            vdot = jnp.where((v <= 0.0) & (vdot < 0.0), 0.0, vdot)  # a car stops
            a = disturbance[0]
            a = jnp.where((vl <= 0.0) & (a < 0.0), 0.0, a)
            a = jnp.where((vl >= LEAD_SPEED_CAP) & (a > 0.0), 0.0, a)
            return jnp.array([vdot, a, vl - v])

        def optimal_control_and_disturbance(self, state: Any, time: Any, grad: Any) -> Any:
            # vdot increases with u, vdot_lead with a: the extremes are exact (eq. 9.46)
            u = jnp.where(grad[0] >= 0.0, 1.0, -1.0)
            a = jnp.where(grad[1] >= 0.0, -brake, accel)
            return jnp.array([u]), jnp.array([a])

        def partial_max_magnitudes(self, state: Any, time: Any, value: Any, box: Any) -> Any:
            v, vl, _ = state
            vmax = (force + f0 + f1 * jnp.abs(v) + f2 * v * v) / m
            return jnp.array([vmax, max(brake, accel), jnp.abs(vl - v)])

    def headway(states: Any) -> Any:
        return states[..., 2] - p["headway"] * states[..., 0]

    return CruiseDynamics(), headway, None
