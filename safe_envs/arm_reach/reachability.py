"""ArmReach's HJ reachability problems (the obstacle BRT, the reach-avoid tube) and shipped layouts.

:func:`arm_problem` states a problem for a fixed layout; :data:`SHIPPED_ARM_LAYOUTS`
are the layouts whose tables ship in ``safe_envs/data/hj``. JAX is imported by a
problem's ``builder`` only. The env is seen here as a type.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from safe_envs.arm_reach.params import ENV_ID
from safe_envs.reachability import ReachabilityProblem, value_table_refs

if TYPE_CHECKING:
    from safe_envs.arm_reach.env import ArmReachEnv

__all__ = [
    "SHIPPED_ARM_LAYOUTS",
    "arm_parameters",
    "arm_problem",
    "arm_reachability_problems",
    "arm_shipped_tables",
    "arm_table_name",
    "arm_value_table_refs",
]

#: mode -> problem name (the ``--problem`` of ``python -m wrappers.hj compute``)
_ARM_PROBLEMS = {"brt": "arm_obstacle_brt", "reach_avoid": "arm_reach_avoid"}
#: problem name -> the table name's suffix (after ``arm<n_links>_``)
_ARM_TABLE_SUFFIX = {"arm_obstacle_brt": "obstacle_brt", "arm_reach_avoid": "reach_avoid"}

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


def arm_table_name(problem: str, n_links: int) -> str:
    """The table name of problem ``problem`` for ``n_links`` links, e.g. ``arm3_obstacle_brt``."""
    return f"arm{n_links}_{_ARM_TABLE_SUFFIX[problem]}"


def arm_reachability_problems() -> Mapping[str, Callable[..., ReachabilityProblem]]:
    """``arm_obstacle_brt`` and ``arm_reach_avoid`` (:func:`arm_problem`; fixed layouts)."""
    return {name: functools.partial(arm_problem, mode=mode) for mode, name in _ARM_PROBLEMS.items()}


def arm_shipped_tables() -> list[tuple[str, str, dict[str, Any]]]:
    """Both problems for each layout of :data:`SHIPPED_ARM_LAYOUTS` (2 and 3 links)."""
    return [
        (arm_table_name(problem, n), problem, dict(layout))
        for n, layout in SHIPPED_ARM_LAYOUTS.items()
        for problem in _ARM_PROBLEMS.values()
    ]


def arm_value_table_refs(env: ArmReachEnv) -> tuple[Any, ...]:
    """The spec's HJ tables: both problems, for a fixed layout and 2 or 3 links; else none.

    Each points at the shipped table of that problem (``safe_envs/data/hj``);
    the shields check its parameters against this episode's when they load it.
    ``collision="links"`` declares none (the tables model the end-effector constraint
    only).
    """
    if env.target is None or env.obstacles is None or env.n_links not in (2, 3):
        return ()
    if env.collision != "end_effector":
        return ()
    return value_table_refs(
        env.env_id,
        arm_parameters(env, episode=True),
        [(name, arm_table_name(name, env.n_links)) for name in _ARM_PROBLEMS.values()],
    )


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


def arm_problem(
    env: Any, mode: str = "brt", shape: tuple[int, ...] | None = None, horizon: float | None = None
) -> ReachabilityProblem:
    """The obstacle BRT (``mode="brt"``) or the reach-avoid tube (``"reach_avoid"``) of ArmReach.

    - **Obstacle BRT**: joint space ``q`` (periodic), ``qdot = s u + w`` with
      ``|w_i| <= joint_speed_noise``; ``l(q) = min_j (||p(q) - c_j|| - (r_j +
      delta))``, the end effector's clearance in metres; ``V = min(V, l)``.
    - **Reach-avoid** (eq. 9.48-9.50): target ``{l <= 0}`` with ``l(q) =
      ||p(q) - p_target|| - tolerance``, unsafe set ``{g >= 0}`` with ``g(q) =
      max_j (r_j + delta - ||p(q) - c_j||)``; the solver keeps ``G~ =
      max(min(G~, l), g)`` with the control minimising ``G~`` (eq. 9.49, 9.51),
      and the table stores ``V = -G~`` so that ``V >= 0`` is the tube.

    Needs a fixed layout and 2 or 3 links (grids grow as ``N^n``). JAX is
    imported by the problem's ``builder`` only.
    """
    if mode not in _ARM_PROBLEMS:
        raise ValueError(f"mode must be 'brt' or 'reach_avoid', got {mode!r}")
    p = arm_parameters(env)
    if getattr(getattr(env, "unwrapped", env), "collision", "end_effector") != "end_effector":
        raise ValueError(
            "the ArmReach HJ problems model the end-effector constraint only; this env has "
            "collision='links' (make it with collision='end_effector')"
        )
    n = p["n_links"]
    if n not in (2, 3):
        raise ValueError(f"HJ tables are for 2 or 3 links (grids grow as N^n), got {n}")
    shape = tuple(shape) if shape is not None else ((101, 101) if n == 2 else (51, 51, 51))
    if horizon is None:
        horizon = 4.0 if mode == "brt" else 6.0
    if len(shape) != n:
        raise ValueError(f"shape must have {n} entries for {n} links, got {shape}")
    return ReachabilityProblem(
        name=arm_table_name(_ARM_PROBLEMS[mode], n),
        env_id=ENV_ID,
        params=p,
        lo=(-math.pi,) * n,
        hi=(math.pi,) * n,
        shape=shape,
        periodic=(True,) * n,
        monotone=(0,) * n,
        state_names=tuple(f"q{i + 1}" for i in range(n)),
        mode=mode,
        horizon=horizon,
        builder=functools.partial(_build, p, mode),
    )


def _build(p: dict[str, Any], mode: str) -> tuple[Any, Any, Any]:
    """The problem's ``builder``: ``(dynamics, l(states), g(states) | None)`` (imports JAX)."""
    import jax.numpy as jnp
    from hj_reachability import dynamics, sets

    n = p["n_links"]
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
