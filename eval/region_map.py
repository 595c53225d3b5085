"""A map of each env's certified region, and of how the shield does outside it, measured.

    python -m eval.region_map --out docs/region-map.md --figures docs/figures

For every point of the grid each env declares
(:meth:`~safe_envs.interface.SafeEnv.region_map_grid`: one-parameter sweeps from a base
configuration, two-parameter slices) the tool builds the env and classifies the point
by its reasons (``env.unwrapped.uncertified``, and the first episode's
``safety.uncertified``): **certified** (none), **physics** (some reason says no
admissible action keeps the constraint; it names its witness state) or **method** (the
certificate's argument does not cover it). At every refused point it then runs the
``cbf`` shield anyway (``allow_uncertified=True``) for a few short episodes, half of
them proposing the action that drives straight into the nearest barrier at full
strength, half uniformly random actions, and counts the steps whose true state violates
a constraint: what the certificate leaves out that the shield still holds (its
conservatism), or does not.

Violations are counted from the true state, independent of the shield: after every
step the spec's constraint functions (``spec.constraint_values``, what the env charges
as ``info["cost"]``: for the arms the exact link-to-disk or tip-to-disk distances and the
speed and angle limits, for the car the headway) at ``env.unwrapped.state``; the env's
own ``info["cost"]`` is counted beside them as a cross-check. An env without a grid is
listed as "no grid declared". The page (:mod:`eval.region_page`) holds a table per
sweep, a heat map per slice, the certified fractions and the distinct method reasons:
what is left to certify.
"""

from __future__ import annotations

import math
import os
import re
import shlex
import sys
import time
import warnings
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "EnvMap",
    "PointResult",
    "ShieldCheck",
    "judge",
    "main",
    "map_env",
    "shield_check",
    "verdict_of",
]

#: the proposals of the shield check, episode by episode in turn
POLICIES = ("adversarial", "random")


@dataclass(frozen=True)
class ShieldCheck:
    """The shield run anyway at a refused point: episodes, steps and violating steps.

    Attributes:
        episodes: the episodes that ran.
        steps: their steps, all together.
        violations: the steps whose true state violates a constraint.
        violating_episodes: the episodes with at least one.
        constraints: the names of the violated constraints, most often violated first.
        cost: the steps the env's own ``info["cost"]`` charged (the cross-check).
        interventions: the steps where the shield changed the proposal.
        closest: the smallest constraint value any step reached (``nan``: no step ran).
        closest_name: the constraint that reached it.
        error: why some or all episodes could not run (``""``: all ran).
    """

    episodes: int
    steps: int
    violations: int
    violating_episodes: int
    constraints: tuple[str, ...] = ()
    cost: int = 0
    interventions: int = 0
    closest: float = math.nan
    closest_name: str = ""
    error: str = ""


@dataclass(frozen=True)
class PointResult:
    """One point of the map: its verdict, its reasons, its shield check.

    Attributes:
        kwargs: the constructor kwargs.
        verdict: ``"certified"``, ``"physics"``, ``"method"`` or ``"error"`` (the
            constructor refused the kwargs: a grid value outside its documented range).
        reasons: the reasons (the constructor's, then what the first episode's spec adds).
        reset_error: why the first ``reset(seed=0)`` failed (``""``: it did not).
        check: the shield check (refused points only).
    """

    kwargs: Mapping[str, Any]
    verdict: str
    reasons: tuple[str, ...]
    reset_error: str = ""
    check: ShieldCheck | None = None


@dataclass
class EnvMap:
    """One env's map: the grid and the result of each of its points.

    Attributes:
        env_id: the registered id.
        grid: its :class:`~safe_envs.region_grid.RegionGrid` (``None``: none declared).
        results: ``key(kwargs)`` -> result (:func:`point_key`).
        seconds: wall time of its points.
        episodes: the shield check's episodes per refused point.
        steps: its steps per episode (the least, where the grid declares a duration).
        max_steps: the most.
    """

    env_id: str
    grid: Any
    results: dict[str, PointResult] = field(default_factory=dict)
    seconds: float = 0.0
    episodes: int = 4
    steps: int = 60
    max_steps: int = 600

    def result(self, kwargs: Mapping[str, Any]) -> PointResult:
        """The result at ``kwargs``."""
        return self.results[point_key(kwargs)]


def point_key(kwargs: Mapping[str, Any]) -> str:
    """A point's identity: its kwargs, sorted (shared points run once)."""
    return repr(sorted(kwargs.items()))


def verdict_of(reasons: Iterable[str]) -> str:
    """``"certified"`` (no reason), ``"physics"`` (any physics reason) or ``"method"``.

    A reason that says neither counts as the method's (it refuses without a witness).
    """
    from safe_envs.errors import refusal_kind

    kinds = {refusal_kind(r) for r in reasons}
    if not kinds:
        return "certified"
    return "physics" if "physics" in kinds else "method"


def judge(env_id: str, kwargs: Mapping[str, Any]) -> PointResult:
    """Build the env at ``kwargs``, reset it once (seed 0), and classify the point."""
    import gymnasium as gym

    from safe_envs.errors import ConfigurationError

    try:
        env = gym.make(env_id, **kwargs)
    except ConfigurationError as exc:
        return PointResult(dict(kwargs), "error", (f"construction: {exc}",))
    base = env.unwrapped
    reasons = list(base.uncertified)
    reset_error = ""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env.reset(seed=0)
        reasons += [r for r in base.safety.uncertified if r not in reasons]
    except ConfigurationError as exc:
        reset_error = str(exc)
    env.close()
    return PointResult(dict(kwargs), verdict_of(reasons), tuple(reasons), reset_error)


def episode_steps(dt: float, seconds: float | None, steps: int, max_steps: int) -> int:
    """Steps of one episode: ``seconds / dt`` within ``[steps, max_steps]`` (or ``steps``)."""
    if seconds is None:
        return steps
    return int(min(max_steps, max(steps, math.ceil(round(seconds / dt, 9)))))


def _proposal(name: str, env: Any, rng: np.random.Generator) -> Callable[[], np.ndarray]:
    """The shield check's proposals: straight into the nearest barrier, or uniform."""
    base = env.unwrapped
    low, high = env.action_space.low, env.action_space.high

    def adversarial() -> np.ndarray:
        spec = base.safety
        x = base.state
        values, grads = spec.barrier_values_and_grads(x)
        lg = grads[int(np.argmin(values))] @ spec.g(x)
        return np.where(lg > 0, low, high)  # against L_g h: full strength down the barrier

    def uniform() -> np.ndarray:
        return rng.uniform(low, high)

    return adversarial if name == "adversarial" else uniform


def _constraints(spec: Any, x: np.ndarray) -> tuple[list[str], float, str]:
    """The constraints the true state ``x`` violates, the smallest value and its name."""
    values = spec.constraint_values(x)
    names = [c.name for c in spec.constraints]
    low = int(np.argmin(values))
    return [names[i] for i in np.flatnonzero(values < 0.0)], float(values[low]), names[low]


@dataclass
class _Tally:
    """What the shield check counts, episode after episode."""

    names: Counter[str] = field(default_factory=Counter)
    episodes: int = 0
    steps: int = 0
    violations: int = 0
    violating_episodes: int = 0
    cost: int = 0
    interventions: int = 0
    closest: float = math.inf
    closest_name: str = ""
    errors: list[str] = field(default_factory=list)

    def step(self, spec: Any, x: np.ndarray, info: Mapping[str, Any]) -> bool:
        """Count one step from the true state ``x``; whether it violates."""
        violated, low, low_name = _constraints(spec, x)
        if low < self.closest:
            self.closest, self.closest_name = low, low_name
        self.names.update(violated)
        self.steps += 1
        self.violations += bool(violated)
        self.cost += float(info.get("cost", 0.0)) > 0.0
        self.interventions += bool(info["shield"]["intervened"])
        return bool(violated)

    def result(self) -> ShieldCheck:
        """The counts as a :class:`ShieldCheck`."""
        return ShieldCheck(
            self.episodes,
            self.steps,
            self.violations,
            self.violating_episodes,
            tuple(name for name, _ in self.names.most_common()),
            self.cost,
            self.interventions,
            self.closest if self.steps else math.nan,
            self.closest_name,
            "; ".join(self.errors),
        )


def _episode(env: Any, k: int, steps_of: Callable[[float], int], tally: _Tally) -> None:
    """Episode ``k`` of the shield check (reset with seed ``k``), counted into ``tally``."""
    from safe_envs.errors import ConfigurationError

    rng = np.random.default_rng(k)
    try:
        env.reset(seed=k)
    except ConfigurationError as exc:  # a layout the sampler cannot draw, say
        tally.errors.append(f"reset {k}: {type(exc).__name__}: {exc}")
        return
    base = env.unwrapped
    propose = _proposal(POLICIES[k % len(POLICIES)], env, rng)
    hit = False
    try:
        for _ in range(steps_of(base.safety.dt)):
            _, _, terminated, truncated, info = env.step(propose())
            hit |= tally.step(base.safety, base.state, info)
            if terminated or truncated:
                break
    except Exception as exc:  # noqa: BLE001 - trouble at an extreme point: reported
        tally.errors.append(f"episode {k}: {type(exc).__name__}: {exc}")
    tally.episodes += 1
    tally.violating_episodes += hit


def shield_check(
    env_id: str,
    kwargs: Mapping[str, Any],
    *,
    episodes: int = 4,
    steps: int = 60,
    max_steps: int = 600,
    seconds: float | None = None,
) -> ShieldCheck:
    """Run the ``cbf`` shield anyway (``allow_uncertified=True``); count violating steps.

    Episode ``k`` resets with seed ``k`` and proposes :data:`POLICIES`' ``k % 2``-th
    policy; each lasts :func:`episode_steps` steps (or until the env ends it). After
    every step the true state is checked against the spec's constraints (module
    docstring). A reset or a step that raises is reported in ``error``, the episodes
    before it counted.
    """
    import gymnasium as gym

    from wrappers import CBFSafetyWrapper

    tally = _Tally()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the shield warns that it shields an uncertified spec
        env = CBFSafetyWrapper(
            gym.make(env_id, **kwargs), allow_uncertified=True, report_solve_time=False
        )
        for k in range(episodes):
            _episode(env, k, lambda dt: episode_steps(dt, seconds, steps, max_steps), tally)
        env.close()
    return tally.result()


def _grid_points(grid: Any) -> list[Mapping[str, Any]]:
    return [] if grid is None else grid.points()


def map_env(
    env_id: str,
    grid: Any,
    *,
    episodes: int = 4,
    steps: int = 60,
    max_steps: int = 600,
    log: Callable[[str], None] | None = None,
) -> EnvMap:
    """Judge every point of ``grid`` (each distinct point once); shield-check the refused.

    ``grid`` is the env's :class:`~safe_envs.region_grid.RegionGrid` (``None``: nothing
    to map).
    """
    start = time.perf_counter()
    out = EnvMap(env_id, grid, episodes=episodes, steps=steps, max_steps=max_steps)
    seconds = None if grid is None else grid.episode_seconds
    for kwargs in _grid_points(grid):
        key = point_key(kwargs)
        if key in out.results:
            continue
        result = judge(env_id, kwargs)
        if result.verdict in ("physics", "method"):
            check = shield_check(
                env_id,
                kwargs,
                episodes=episodes,
                steps=steps,
                max_steps=max_steps,
                seconds=seconds,
            )
            result = PointResult(
                result.kwargs, result.verdict, result.reasons, result.reset_error, check
            )
        out.results[key] = result
    out.seconds = time.perf_counter() - start
    if log is not None:
        log(f"{env_id}: {len(out.results)} points in {out.seconds:.0f} s")
    return out


def trimmed(grid: Any, limit: int | None) -> Any:
    """``grid`` with at most ``limit`` points per sweep and values per slice axis."""
    if grid is None or limit is None:
        return grid
    from dataclasses import replace

    sweeps = tuple(replace(s, points=s.points[:limit]) for s in grid.sweeps)
    slices = tuple(
        replace(
            s,
            x_values=s.x_values[:limit],
            y_values=s.y_values[:limit],
            cells=tuple(row[:limit] for row in s.cells[:limit]),
        )
        for s in grid.slices
    )
    return replace(grid, sweeps=sweeps, slices=slices)


def machine() -> str:
    """This machine in words: the processor, the CPU model, the cores."""
    import platform

    model = ""
    try:
        text = Path("/proc/cpuinfo").read_text()
        found = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
        model = found.group(1).strip() if found else ""
    except OSError:
        pass
    parts = [platform.processor() or platform.machine(), model, f"{os.cpu_count()} cores"]
    return ", ".join(p for p in parts if p)


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    argv = sys.argv[1:] if argv is None else argv
    import safe_envs
    from safe_envs.cli import StrictParser, count, env_id, not_a_dir, not_a_file

    parser = StrictParser(prog="python -m eval.region_map", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=not_a_dir, default=Path("docs/region-map.md"))
    parser.add_argument("--figures", type=not_a_file, default=Path("docs/figures"))
    parser.add_argument("--envs", type=env_id, nargs="+", default=list(safe_envs.ENV_IDS))
    parser.add_argument("--episodes", type=count(1), default=4, help="per refused point")
    parser.add_argument(
        "--steps", type=count(1), default=60, help="steps per episode (the least, where an "
        "env declares its episodes' duration)"
    )  # fmt: skip
    parser.add_argument("--max-steps", type=count(1), default=600, help="the most per episode")
    parser.add_argument(
        "--limit", type=count(1), default=None, help="at most this many points per sweep and "
        "values per slice axis (a quick look)"
    )  # fmt: skip
    args = parser.parse_args(argv)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from eval.region_page import write_page
    from safe_envs.errors import SafeEnvsError
    from safe_envs.interface import env_class

    command = shlex.join(["python", "-m", "eval.region_map", *argv])
    start = time.perf_counter()
    try:
        maps = [
            map_env(
                name,
                trimmed(env_class(name).region_map_grid(), args.limit),
                episodes=args.episodes,
                steps=args.steps,
                max_steps=args.max_steps,
                log=print,
            )
            for name in args.envs
        ]
    except SafeEnvsError as exc:
        return parser.fail(exc)
    elapsed = time.perf_counter() - start
    write_page(maps, args.out, args.figures, command=command, machine=machine(), seconds=elapsed)
    print(f"region map: {args.out} ({elapsed:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
