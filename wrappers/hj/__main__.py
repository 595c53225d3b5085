r"""``python -m wrappers.hj``: compute HJ value tables, or describe one.

    python -m wrappers.hj compute --env safe_envs/AdaptiveCruise-v0 --out hj_tables/acc.npz
    python -m wrappers.hj compute --env safe_envs/ArmReach-v0 --problem arm_reach_avoid \\
        --env-kwargs n_links:2 "target:[-0.6, 1.2]" "obstacles:[[0.6, 1.3, 0.2]]"
    python -m wrappers.hj show hj_tables/acc.npz

Use a computed table with ``--shield hj --shield-kwargs table:PATH`` (or
``hj_cbf``). Computing needs the ``hj`` extra (JAX, hj_reachability). The
arguments are checked before anything is computed (the env, its keys and
values, the problem, the grid, the accuracy): a mistake is one line on stderr
and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
from pathlib import Path
from typing import Any

from safe_envs.cli import (
    StrictParser,
    check_env_kwargs,
    count,
    existing_file,
    not_a_dir,
    number,
    parse_json_key_values,
)
from safe_envs.cli import env_id as env_id_type
from safe_envs.errors import ConfigurationError, SafeEnvsError, check_choice

#: the accuracies of ``hj_reachability.SolverSettings.with_accuracy``
ACCURACIES = ("low", "medium", "high", "very_high")


def parse_env_kwargs(items: list[str]) -> dict[str, Any]:
    """``["a:1", "b:[1, 2]", "c:x"]`` -> ``{"a": 1, "b": [1, 2], "c": "x"}`` (JSON, else text)."""
    return parse_json_key_values(items, "--env-kwargs")


def _problem_choices() -> str:
    """``"Env-v0: a, b; ..."``: each registered env's reachability problems, for ``--help``."""
    import safe_envs
    from safe_envs.interface import env_class

    parts = []
    for env_id in safe_envs.ENV_IDS:
        names = list(getattr(env_class(env_id), "reachability_problems", dict)())
        if names:
            parts.append(f"{env_id.split('/')[-1]}: {', '.join(names)}")
    return "; ".join(parts)


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    import sys

    argv = sys.argv[1:] if argv is None else argv
    parser = StrictParser(prog="python -m wrappers.hj", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("compute", help="solve a reachability problem and save its table")
    c.add_argument("--env", type=env_id_type, required=True, help="environment id")
    c.add_argument(
        "--problem",
        default=None,
        help="one of the env's reachability_problems() (default: its default problem): "
        + _problem_choices(),
    )
    c.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    c.add_argument(
        "--shape", type=count(2, 1001), nargs="+", default=None, help="grid points per axis"
    )
    c.add_argument(
        "--horizon", type=number(0.0, low_inclusive=False), default=None, help="tube horizon, s"
    )
    c.add_argument("--accuracy", default="medium", choices=ACCURACIES, help=", ".join(ACCURACIES))
    c.add_argument(
        "--out", type=not_a_dir, default=None, help="table file (default: hj_tables/PROBLEM.npz)"
    )
    c.add_argument("--no-progress", dest="progress", action="store_false")
    sh = sub.add_parser("ship", help="recompute the tables shipped in safe_envs/data/hj")
    sh.add_argument("--no-progress", dest="progress", action="store_false")
    s = sub.add_parser("show", help="print a table's header")
    s.add_argument("path", type=existing_file)
    args = parser.parse_args(argv)
    try:
        if args.command == "show":
            from wrappers.hj.table import ValueTable

            table = ValueTable.load(args.path)
            print(
                json.dumps(
                    {**table.header(), "shape": list(table.values.shape), "sha256": table.digest},
                    indent=2,
                )
            )
            return 0
        if args.command == "ship":
            return _ship(args.progress)
        return _compute(args, shlex.join(["python", "-m", "wrappers.hj", *argv]))
    except SafeEnvsError as exc:
        return parser.fail(exc)


def _ship(progress: bool) -> int:
    """Recompute every shipped table (the list is :func:`safe_envs.reachability.shipped_tables`)."""
    from safe_envs.reachability import TABLE_DIR, shipped_tables

    for name, env_id, problem, env_kwargs in shipped_tables():
        argv = ["compute", "--env", env_id, "--problem", problem,
                "--out", str(TABLE_DIR / f"{name}.npz")]  # fmt: skip
        if env_kwargs:
            argv += ["--env-kwargs", *(f"{k}:{json.dumps(v)}" for k, v in env_kwargs.items())]
        if main(argv + ([] if progress else ["--no-progress"])) != 0:
            return 2
    return 0


def _check_compute(args: argparse.Namespace) -> dict[str, Any]:
    """The env's kwargs (checked against its constructor) once ``--problem`` is one of its own."""
    from safe_envs.interface import env_class

    env_kwargs = parse_env_kwargs(args.env_kwargs)
    check_env_kwargs(args.env, env_kwargs)
    problems = list(getattr(env_class(args.env), "reachability_problems", dict)())
    if not problems:
        raise ConfigurationError(f"--env {args.env} declares no reachability problem")
    if args.problem is not None:
        check_choice("--problem", args.problem, problems)
    return env_kwargs


#: grid points a table may have (its values, gradients and the solver's copies fit in memory)
MAX_GRID_POINTS = 20_000_000


def _check_shape(shape: tuple[int, ...], axes: int, name: str) -> None:
    """The grid (``--shape`` or the default): a count per axis, at most :data:`MAX_GRID_POINTS`."""
    grid = " ".join(map(str, shape))
    if len(shape) != axes:
        raise ConfigurationError(
            f"--shape {grid}: {len(shape)} axes, but the problem {name} has {axes}"
        )
    points = math.prod(shape)
    if points > MAX_GRID_POINTS:
        raise ConfigurationError(
            f"--shape {grid}: {points:,} grid points, more than the {MAX_GRID_POINTS:,} a "
            "table may have"
        )


def _compute(args: argparse.Namespace, command: str) -> int:
    import gymnasium as gym

    from safe_envs.reachability import problem_for
    from wrappers.hj.compute import solve_problem

    env_kwargs = _check_compute(args)
    env = gym.make(args.env, **env_kwargs)
    options = {}
    if args.shape:
        options["shape"] = tuple(args.shape)
    if args.horizon:
        options["horizon"] = args.horizon
    try:
        problem = problem_for(env, args.problem, **options)
    except (ValueError, TypeError) as exc:
        if isinstance(exc, SafeEnvsError):
            raise
        raise ConfigurationError(str(exc)) from None
    _check_shape(problem.shape, len(problem.lo), problem.name)
    progress = args.progress
    table = solve_problem(problem, accuracy=args.accuracy, progress=progress)
    table.meta["command"] = command
    out = Path(args.out or f"hj_tables/{problem.name}.npz")
    table.save(out)
    m = table.meta
    safe = float((table.values >= 0).mean())
    print(
        f"{problem.name}: grid {m['shape']}, horizon {m['horizon_s']} s, accuracy "
        f"{m['accuracy']}: {m['compute_time_s']:.1f} s; certified fraction of the grid "
        f"{safe:.1%}; last-snapshot change {m['last_snapshot_max_change']:.3g}"
    )
    print(f"-> {out}  (sha256 {table.digest[:16]}...)")
    print(f"use it with: --shield hj --shield-kwargs table:{out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
