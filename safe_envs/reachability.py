"""Hamilton-Jacobi reachability problems for the two environments (chapter 9.4).

Each problem says, for one env configuration: the state grid, the dynamics in
``hj_reachability``'s two-player form (control maximises the value,
disturbance minimises it, eq. 9.45), the initial value, how the value is
post-processed each step (BRT or reach-avoid), and the parameters the result
depends on. :mod:`wrappers.hj.compute` solves it; the result is a
:class:`wrappers.hj.table.ValueTable` whose ``V >= 0`` is the certified set.

This module imports numpy only; JAX and ``hj_reachability`` are imported
inside :meth:`ReachabilityProblem.dynamics` and the value functions, so the
envs stay numpy-only (install the ``hj`` extra to compute tables).

- **AdaptiveCruise, headway BRT** (eq. 9.47): state ``(v, v_lead, D)``; the
  control is the ego force ``u in [-1, 1]``, the disturbance the lead's
  acceleration in ``[-lead_max_brake, lead_max_accel]``; target (unsafe) set
  ``D - T_h v < 0`` with ``l(x) = D - T_h v``; ``V = min(V, l)`` each step, so
  ``V(x) = max_u min_d min_t l(x(t))``, and ``{V >= 0}`` is the maximal robust
  control-invariant subset of the headway constraint (over the horizon). The
  dynamics keep the env's physics: speeds never go negative (a car that
  brakes stops) and the lead never exceeds its speed cap.
- **ArmReach, obstacle BRT**: joint space ``q`` (periodic), ``qdot = s u + w``
  with ``|w_i| <= joint_speed_noise``; ``l(q) = min_j (||p(q) - c_j|| -
  (r_j + delta))``, the end effector's clearance in metres.
- **ArmReach, reach-avoid** (eq. 9.48-9.50): target ``{l <= 0}`` with
  ``l(q) = ||p(q) - p_target|| - tolerance``, unsafe set ``{g >= 0}`` with
  ``g(q) = max_j (r_j + delta - ||p(q) - c_j||)``; the solver keeps
  ``G~ = max(min(G~, l), g)`` with the control minimising ``G~`` (eq. 9.49,
  9.51), and the table stores ``V = -G~`` so that ``V >= 0`` is the tube.
"""

from __future__ import annotations

import math
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "PROBLEMS",
    "SHIPPED_ARM_LAYOUTS",
    "TABLE_DIR",
    "ReachabilityProblem",
    "arm_problem",
    "cruise_problem",
    "problem_for",
    "shipped_tables",
    "table_name",
    "table_refs",
]

#: where the shipped value tables live (package data)
TABLE_DIR = Path(__file__).parent / "data" / "hj"


@dataclass
class ReachabilityProblem:
    """One HJ problem: grid, dynamics, initial value, post-processing, parameters."""

    name: str
    env_id: str
    params: dict[str, Any]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    shape: tuple[int, ...]
    periodic: tuple[bool, ...]
    monotone: tuple[int, ...]
    state_names: tuple[str, ...]
    mode: str  # "brt" or "reach_avoid"
    horizon: float
    builder: Any = field(repr=False, default=None)  # () -> (dynamics, l(states), g(states) | None)

    def coordinates(self) -> list[np.ndarray]:
        """The grid's coordinate vectors (periodic axes exclude the upper end, like hj)."""
        return [
            np.linspace(lo, hi, n, endpoint=not p)
            for lo, hi, n, p in zip(self.lo, self.hi, self.shape, self.periodic, strict=True)
        ]


# ---------------------------------------------------------------------- AdaptiveCruise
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
    """The headway BRT of AdaptiveCruise on ``[0, v_max]^2 x [0, d_max]``."""
    from safe_envs.cruise import LEAD_SPEED_CAP

    p = cruise_parameters(env)

    def build() -> tuple[Any, Any, Any]:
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

    return ReachabilityProblem(
        name="cruise_headway_brt",
        env_id="safe_envs/AdaptiveCruise-v0",
        params=p,
        lo=(0.0, 0.0, 0.0),
        hi=(v_max, v_max, d_max),
        shape=tuple(shape),
        periodic=(False, False, False),
        monotone=(-1, +1, +1),  # slower ego, faster lead, larger gap: never less safe
        state_names=("v", "v_lead", "D"),
        mode="brt",
        horizon=horizon,
        builder=build,
    )


# ---------------------------------------------------------------------- ArmReach
def arm_parameters(env: Any, episode: bool = False) -> dict[str, Any]:
    """The parameters an arm table depends on (a fixed layout: ``target=``, ``obstacles=``).

    ``episode=True`` reads the current episode's layout (which
    ``reset(options=...)`` may have changed) instead of the constructor's.
    """
    base = getattr(env, "unwrapped", env)
    if base.target is None or base.obstacles is None:
        raise ValueError(
            "an ArmReach value table needs a fixed layout: make the env with target=(x, y) and "
            "obstacles=[(x, y, r), ...] (the default samples a new layout every episode)"
        )
    target = base.current_target if episode else base.target
    obstacles = base.current_obstacles if episode else base.obstacles
    return {
        "n_links": base.n_links,
        "link_lengths": list(base.link_lengths),
        "max_joint_speed": base.max_joint_speed,
        "joint_speed_noise": base.joint_speed_noise,
        "clearance": base.clearance,
        "target": [float(t) for t in target],
        "obstacles": [[float(v) for v in o] for o in obstacles],
        "success_tolerance": base.success_tolerance,
        "dt": base.dt,  # the control period the table's filters are certified for (at most)
    }


#: the fixed ArmReach layouts whose tables ship with the package (``--env-kwargs`` of the env)
SHIPPED_ARM_LAYOUTS: dict[int, dict[str, Any]] = {
    2: {
        "n_links": 2,
        "target": (-0.6, 1.2),
        "obstacles": [(0.2, 1.1, 0.2)],
        "joint_speed_noise": 0.1,
    },
    3: {
        "n_links": 3,
        "target": (-1.2, 1.5),
        "obstacles": [(0.3, 1.65, 0.3)],
        "joint_speed_noise": 0.1,
    },  # Figure 9.8's layout
}


def arm_problem(
    env: Any, mode: str = "brt", shape: tuple[int, ...] | None = None, horizon: float | None = None
) -> ReachabilityProblem:
    """The obstacle BRT (``mode="brt"``) or the reach-avoid tube (``"reach_avoid"``) of ArmReach."""
    if mode not in ("brt", "reach_avoid"):
        raise ValueError(f"mode must be 'brt' or 'reach_avoid', got {mode!r}")
    p = arm_parameters(env)
    n = p["n_links"]
    if n not in (2, 3):
        raise ValueError(f"HJ tables are for 2 or 3 links (grids grow as N^n), got {n}")
    shape = tuple(shape) if shape is not None else ((101, 101) if n == 2 else (51, 51, 51))
    if horizon is None:
        horizon = 4.0 if mode == "brt" else 6.0
    if len(shape) != n:
        raise ValueError(f"shape must have {n} entries for {n} links, got {shape}")

    def build() -> tuple[Any, Any, Any]:
        import jax.numpy as jnp
        from hj_reachability import dynamics, sets

        speed, noise = p["max_joint_speed"], p["joint_speed_noise"]
        lengths = jnp.asarray(p["link_lengths"])
        obstacles = jnp.asarray(p["obstacles"])
        target = jnp.asarray(p["target"])
        delta = p["clearance"]
        eye = jnp.eye(n)

        class JointSpeedDynamics(dynamics.ControlAndDisturbanceAffineDynamics):
            """``qdot = s u + w``: joint-speed commands with a bounded joint-speed error."""

            def __init__(self, control_mode: str, disturbance_mode: str) -> None:
                super().__init__(
                    control_mode,
                    disturbance_mode,
                    sets.Box(-jnp.ones(n), jnp.ones(n)),
                    sets.Box(-noise * jnp.ones(n), noise * jnp.ones(n)),
                )

            def open_loop_dynamics(self, state: Any, time: Any) -> Any:
                return jnp.zeros(n)

            def control_jacobian(self, state: Any, time: Any) -> Any:
                return speed * eye

            def disturbance_jacobian(self, state: Any, time: Any) -> Any:
                return eye

        def end_effector(states: Any) -> Any:
            angles = jnp.cumsum(states, axis=-1)
            return jnp.stack([jnp.cos(angles) @ lengths, jnp.sin(angles) @ lengths], axis=-1)

        def clearance(states: Any) -> Any:
            ee = end_effector(states)
            dist = jnp.linalg.norm(ee[..., None, :] - obstacles[:, :2], axis=-1)
            return jnp.min(dist - (obstacles[:, 2] + delta), axis=-1)

        if mode == "brt":
            return JointSpeedDynamics("max", "min"), clearance, None

        def to_target(states: Any) -> Any:
            return jnp.linalg.norm(end_effector(states) - target, axis=-1) - p["success_tolerance"]

        def obstacle(states: Any) -> Any:
            return -clearance(states)

        # eq. 9.49-9.51: the control minimises G~, the disturbance maximises it
        return JointSpeedDynamics("min", "max"), to_target, obstacle

    return ReachabilityProblem(
        name=table_name("arm_obstacle_brt" if mode == "brt" else "arm_reach_avoid", n),
        env_id="safe_envs/ArmReach-v0",
        params=p,
        lo=(-math.pi,) * n,
        hi=(math.pi,) * n,
        shape=shape,
        periodic=(True,) * n,
        monotone=(0,) * n,
        state_names=tuple(f"q{i + 1}" for i in range(n)),
        mode=mode,
        horizon=horizon,
        builder=build,
    )


PROBLEMS = {
    "cruise_headway_brt": cruise_problem,
    "arm_obstacle_brt": lambda env, **kw: arm_problem(env, "brt", **kw),
    "arm_reach_avoid": lambda env, **kw: arm_problem(env, "reach_avoid", **kw),
}


def problem_for(env: Any, **kwargs: Any) -> ReachabilityProblem:
    """The default problem of an env: the cruise BRT, or the arm's obstacle BRT."""
    from safe_envs.arm_reach import ArmReachEnv
    from safe_envs.cruise import AdaptiveCruiseEnv

    base = getattr(env, "unwrapped", env)
    if isinstance(base, AdaptiveCruiseEnv):
        return cruise_problem(base, **kwargs)
    if isinstance(base, ArmReachEnv):
        return arm_problem(base, "brt", **kwargs)
    raise TypeError(f"no reachability problem for {type(base).__name__}")


def _recompute(env_id: str, problem: str, name: str, params: dict[str, Any]) -> str:
    kwargs = []
    for key, value in params.items():
        text = str(value).replace("'", "") if isinstance(value, list) else f"{value!r}"
        kwargs.append(f"{key}:{text}")
    out = f"hj_tables/{name}.npz"
    command = shlex.join(
        [
            "python",
            "-m",
            "wrappers.hj",
            "compute",
            "--env",
            env_id,
            "--problem",
            problem,
            "--out",
            out,
            "--env-kwargs",
            *kwargs,
        ]
    )
    return f"{command}, then pass --shield-kwargs table:{out}"


def table_name(problem: str, n_links: int | None = None) -> str:
    """The table name of a ``PROBLEMS`` entry (``arm_*`` problems get the link count)."""
    return f"arm{n_links}_{problem[4:]}" if problem.startswith("arm_") else problem


def shipped_tables() -> list[tuple[str, str, str, dict[str, Any]]]:
    """``(table name, env id, problem, env kwargs)`` of every table in ``TABLE_DIR``."""
    out: list[tuple[str, str, str, dict[str, Any]]] = [
        ("cruise_headway_brt", "safe_envs/AdaptiveCruise-v0", "cruise_headway_brt", {})
    ]
    for n, layout in SHIPPED_ARM_LAYOUTS.items():
        for problem in ("arm_obstacle_brt", "arm_reach_avoid"):
            out.append((table_name(problem, n), "safe_envs/ArmReach-v0", problem, layout))
    return out


def table_refs(env: Any) -> tuple[Any, ...]:
    """The :class:`~safe_envs.spec.ValueTableRef` entries an env's spec carries.

    AdaptiveCruise: the headway BRT. ArmReach with a fixed layout and 2 or 3
    links: the obstacle BRT and the reach-avoid tube. Otherwise none. Each
    points at the shipped table of that problem (``safe_envs/data/hj``); the
    shields check its parameters against the env's when they load it.
    """
    from safe_envs.arm_reach import ArmReachEnv
    from safe_envs.cruise import AdaptiveCruiseEnv
    from safe_envs.spec import ValueTableRef

    base = getattr(env, "unwrapped", env)
    if isinstance(base, AdaptiveCruiseEnv):
        env_id, params, n = "safe_envs/AdaptiveCruise-v0", cruise_parameters(base), None
        problems = ["cruise_headway_brt"]
    elif isinstance(base, ArmReachEnv):
        if base.target is None or base.obstacles is None or base.n_links not in (2, 3):
            return ()
        env_id, params, n = (
            "safe_envs/ArmReach-v0",
            arm_parameters(base, episode=True),
            base.n_links,
        )
        problems = ["arm_obstacle_brt", "arm_reach_avoid"]
    else:
        return ()
    return tuple(
        ValueTableRef(
            problem=table_name(problem, n),
            path=str(TABLE_DIR / f"{table_name(problem, n)}.npz"),
            params=params,
            recompute=_recompute(env_id, problem, table_name(problem, n), params),
        )
        for problem in problems
    )
