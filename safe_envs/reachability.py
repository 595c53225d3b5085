"""Hamilton-Jacobi reachability problems (chapter 9.4): the generic part.

A :class:`ReachabilityProblem` says, for one env configuration: the state
grid, the dynamics in ``hj_reachability``'s two-player form (control maximises
the value, disturbance minimises it, eq. 9.45), the initial value, how the
value is post-processed each step (BRT or reach-avoid), and the parameters the
result depends on. :mod:`wrappers.hj.compute` solves it; the result is a
:class:`wrappers.hj.table.ValueTable` whose ``V >= 0`` is the certified set.

The problems themselves belong to the envs: each declares them through
:meth:`safe_envs.interface.SafeEnv.reachability_problems` (with its
:attr:`~safe_envs.interface.SafeEnv.default_reachability_problem`) and the
tables that ship in :data:`TABLE_DIR` through
:meth:`~safe_envs.interface.SafeEnv.shipped_tables`; the env's spec points at
its tables with :func:`value_table_refs`. This module names no env.

It imports numpy only; JAX and ``hj_reachability`` are imported inside each
problem's ``builder``, so the envs stay numpy-only (install the ``hj`` extra
to compute tables).
"""

from __future__ import annotations

import importlib
import shlex
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from safe_envs.errors import check_choice
from safe_envs.spec import ValueTableRef

__all__ = [
    "TABLE_DIR",
    "ReachabilityProblem",
    "problem_for",
    "problems",
    "recompute_command",
    "shipped_tables",
    "value_table_refs",
]

#: where the shipped value tables live (package data)
TABLE_DIR = Path(__file__).parent / "data" / "hj"


@dataclass
class ReachabilityProblem:
    """One HJ problem: grid, dynamics, initial value, post-processing, parameters.

    Attributes:
        name: the table's name (the ``problem`` of its :class:`~safe_envs.spec.ValueTableRef`).
        env_id: the env the table is for.
        params: the plant parameters the table depends on (checked when it is loaded).
        lo, hi, shape, periodic: the grid (periodic axes exclude the upper end).
        monotone: per axis, ``+1`` (``-1``) if the value never decreases (increases)
            along it, ``0`` if unknown.
        state_names: the axes' names.
        mode: ``"brt"`` (``V = min(V, l)``) or ``"reach_avoid"``
            (``G~ = max(min(G~, l), g)``, stored as ``V = -G~``).
        horizon: the tube's horizon, s.
        builder: ``() -> (dynamics, l(states), g(states) | None)`` (imports JAX).
    """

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


# ---------------------------------------------------------------------- an env's problems
def problems(env: Any) -> Mapping[str, Callable[..., ReachabilityProblem]]:
    """The reachability problems an env declares (``env`` may be wrapped): name -> factory."""
    from safe_envs.interface import safe_env

    return safe_env(env).reachability_problems()


def problem_for(env: Any, problem: str | None = None, **options: Any) -> ReachabilityProblem:
    """The env's problem ``problem`` (default: its ``default_reachability_problem``).

    ``options`` (``shape``, ``horizon``, ...) go to the problem's factory. A
    ``TypeError`` if the env declares no reachability problem.
    """
    from safe_envs.interface import safe_env

    base = safe_env(env)
    declared = base.reachability_problems()
    if not declared:
        raise TypeError(f"{type(base).__name__} declares no reachability problem")
    name = problem if problem is not None else base.default_reachability_problem
    if name is None:
        name = next(iter(declared))
    name = check_choice("problem", name, list(declared))
    return declared[name](base, **options)


# ---------------------------------------------------------------------- table references
def recompute_command(env_id: str, problem: str, table: str, params: Mapping[str, Any]) -> str:
    """The command that computes table ``table`` of ``problem`` for ``params`` (and how to use it).

    ``params`` are given as ``--env-kwargs``; the env's table parameters are
    constructor arguments of the same name (plus the fixed layout, for envs
    whose tables need one).
    """
    kwargs = []
    for key, value in params.items():
        text = str(value).replace("'", "") if isinstance(value, list) else f"{value!r}"
        kwargs.append(f"{key}:{text}")
    out = f"hj_tables/{table}.npz"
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


def value_table_refs(
    env_id: str, params: Mapping[str, Any], tables: Iterable[tuple[str, str]]
) -> tuple[ValueTableRef, ...]:
    """The :class:`~safe_envs.spec.ValueTableRef` entries of a spec, one per ``(problem, table)``.

    Each points at the shipped table ``TABLE_DIR / f"{table}.npz"``, must have
    been computed for ``params`` (the shields check them when they load it),
    and says how to recompute it (``python -m wrappers.hj compute --problem
    problem ...``).
    """
    return tuple(
        ValueTableRef(
            problem=table,
            path=str(TABLE_DIR / f"{table}.npz"),
            params=dict(params),
            recompute=recompute_command(env_id, problem, table, params),
        )
        for problem, table in tables
    )


def shipped_tables() -> list[tuple[str, str, str, dict[str, Any]]]:
    """``(table name, env id, problem, env kwargs)`` of every table in ``TABLE_DIR``.

    Collected from each registered env's :meth:`~safe_envs.interface.SafeEnv.shipped_tables`
    (the classes are imported from their entry points, in :data:`safe_envs.ENV_IDS` order).
    """
    from safe_envs.interface import env_class

    env_ids = importlib.import_module("safe_envs").ENV_IDS
    out: list[tuple[str, str, str, dict[str, Any]]] = []
    for env_id in env_ids:
        cls = env_class(env_id)
        declared = getattr(cls, "shipped_tables", None)
        for table, problem, kwargs in declared() if declared is not None else []:
            out.append((table, env_id, problem, dict(kwargs)))
    return out
