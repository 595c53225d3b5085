r"""Solve an HJ reachability problem with ``hj_reachability`` (JAX) and save its value table.

    python -m wrappers.hj compute --env safe_envs/AdaptiveCruise-v0
    python -m wrappers.hj compute --env safe_envs/ArmReach-v0 --problem arm_reach_avoid \\
        --env-kwargs n_links:2 "target:[-0.6,1.2]" "obstacles:[[0.6,1.3,0.2]]" --shape 101 101

The problem (grid, dynamics, initial value, BRT or reach-avoid) comes from
:mod:`safe_envs.reachability`; the solver is ``hj_reachability.solve`` with
the chosen accuracy (``low``: first order upwind + RK1, ``medium``: ENO2 +
TVD-RK2, ``high``: WENO3 + TVD-RK3, ``very_high``: WENO5 + TVD-RK3) and its
progress bar. The solver post-processes the value every step: the BRT keeps
``V = min(V, l)`` (eq. 9.47 as a level set), the reach-avoid tube
``G~ = max(min(G~, l), g)`` (eq. 9.50). Needs the ``hj`` extra
(``pip install safe-envs[hj]``); nothing online does.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from wrappers.hj.table import ValueTable

__all__ = ["solve_problem"]


def _solver_modules() -> tuple[Any, Any, Any]:
    """``(hj_reachability, jax, jax.numpy)``, or an ImportError naming the ``hj`` extra."""
    try:
        import hj_reachability as hj
        import jax
        import jax.numpy as jnp
    except ImportError as exc:  # pragma: no cover - depends on the extra
        raise ImportError(
            "computing value tables needs JAX and hj_reachability: pip install 'safe-envs[hj]' "
            "(the shipped tables work without them)"
        ) from exc
    return hj, jax, jnp


def _grid(hj: Any, problem: Any) -> Any:
    """The solver's grid over the problem's box, periodic along its periodic coordinates."""
    periodic = tuple(i for i, p in enumerate(problem.periodic) if p)
    return hj.Grid.from_lattice_parameters_and_boundary_conditions(
        hj.sets.Box(np.array(problem.lo), np.array(problem.hi)),
        problem.shape,
        periodic_dims=periodic if periodic else None,
    )


def _initial_and_post(
    jnp: Any, problem: Any, grid: Any, target: Any, obstacle: Any
) -> tuple[Any, Callable[[Any, Any], Any]]:
    """The initial value and the per-step post-processing of the BRT or reach-avoid tube."""
    l0 = target(grid.states)
    if problem.mode == "brt":
        initial = l0

        def post(t: Any, v: Any) -> Any:
            return jnp.minimum(v, l0)
    else:
        g0 = obstacle(grid.states)
        initial = jnp.maximum(l0, g0)

        def post(t: Any, v: Any) -> Any:
            return jnp.maximum(jnp.minimum(v, l0), g0)

    return initial, post


def _value_table(
    problem: Any,
    final: np.ndarray,
    accuracy: str,
    change: float,
    elapsed: float,
    versions: dict[str, str],
) -> ValueTable:
    """The table of the final value (``V >= 0`` the certified set) with what it was solved for."""
    stored = final if problem.mode == "brt" else -final  # V >= 0 is the certified set
    coords = problem.coordinates()  # float64 (the solver's grid is float32)
    return ValueTable(
        values=stored,
        coords=coords,
        periodic=list(problem.periodic),
        monotone=list(problem.monotone),
        problem=problem.name,
        params=problem.params,
        meta={
            "env_id": problem.env_id,
            "mode": problem.mode,
            "state_names": list(problem.state_names),
            "shape": list(problem.shape),
            "lo": list(problem.lo),
            "hi": list(problem.hi),
            "horizon_s": problem.horizon,
            "accuracy": accuracy,
            "last_snapshot_max_change": change,
            "compute_time_s": elapsed,
            **versions,
        },
    )


def solve_problem(
    problem: Any, accuracy: str = "medium", progress: bool = True, snapshots: int = 4
) -> ValueTable:
    """Solve ``problem`` (a :class:`safe_envs.reachability.ReachabilityProblem`) to its horizon."""
    hj, jax, jnp = _solver_modules()
    from safe_envs.errors import check_choice

    check_choice("accuracy", accuracy, ["low", "medium", "high", "very_high"])
    start = time.perf_counter()
    dynamics, target, obstacle = problem.builder()
    grid = _grid(hj, problem)
    initial, post = _initial_and_post(jnp, problem, grid, target, obstacle)
    settings = hj.SolverSettings.with_accuracy(accuracy, value_postprocessor=post)
    times = np.linspace(0.0, -problem.horizon, snapshots + 1)
    values = hj.solve(settings, dynamics, grid, times, initial, progress_bar=progress)
    values = np.asarray(jax.device_get(values), dtype=np.float64)
    change = float(np.max(np.abs(values[-1] - values[-2])))
    elapsed = time.perf_counter() - start
    versions = {"hj_reachability": getattr(hj, "__version__", "unknown"), "jax": jax.__version__}
    return _value_table(problem, values[-1], accuracy, change, elapsed, versions)
