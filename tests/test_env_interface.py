"""Every registered env declares the SafeEnv interface, and generic code reaches it only that way.

An env is its package (plus its
registration in ``safe_envs.ENV_IDS`` and its tests). These tests run over every
id in ``safe_envs.ENV_IDS``, so a new env is checked as soon as it is registered:

(a) it subclasses :class:`safe_envs.interface.SafeEnv`, and the interface works
    on a reset env: the nominal controller, the trace signals the declared
    figures read, the report figures (drawn by ``eval.report``), the
    reachability problems and the shipped tables;
(b) no module outside the env's own package (every ``.py`` under ``safe_envs/``,
    ``wrappers/``, ``train/``, ``eval/`` and ``benchmarks/`` except that package's
    files and the registration in ``safe_envs/__init__.py``) imports the env's
    package, and no generic module (those, less every env package, the shared
    wings such as ``safe_envs/arms/`` and ``safe_envs/mujoco_robot/``, and any module
    defining a ``SafeEnv`` subclass, which have their own physics and vocabulary) names what the
    package defines or reads an attribute only that env has (checked on the
    syntax tree);
(c) generic code does not dispatch on the env's id (comparisons, ``startswith``,
    dictionary keys); ids as defaults, in docstrings and in example lists are fine.
"""

from __future__ import annotations

import ast
import functools
import importlib
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import safe_envs
from safe_envs.interface import Line, SafeEnv, SignalFigure, WorkspaceFigure, env_class
from safe_envs.nominal import nominal_policy
from safe_envs.reachability import TABLE_DIR, ReachabilityProblem, problem_for, shipped_tables

ROOT = Path(__file__).resolve().parents[1]
ENV_IDS = sorted(safe_envs.ENV_IDS)
GENERIC_DIRS = ("safe_envs", "wrappers", "train", "eval", "benchmarks")
REGISTRATION = ROOT / "safe_envs" / "__init__.py"

#: Attribute names an env has that generic code uses for something else of its own. Keep
#: this list short: every name here is a hole in the check.
#: - ``_backup``: ArmReach's private backup-action method; the shields (wrappers/filter.py,
#:   wrappers/hj/filters.py) keep their own ``self._backup`` (the spec's backup, read
#:   through ``spec.backup``), which is not the env's attribute.
#: - ``collision``: the arms' collision model option (``"end_effector"``/``"links"``);
#:   ``eval.metrics.Episode.collision`` is the episode's own count of ``info["collision"]``.
ALLOWED_ATTRIBUTES: frozenset[str] = frozenset({"_backup", "collision"})


# ---------------------------------------------------------------------- facts about each env
#: Shared wings: packages of env code that several env packages import (never generic code)
WINGS = (ROOT / "safe_envs" / "arms", ROOT / "safe_envs" / "mujoco_robot")


@dataclass(frozen=True)
class EnvFacts:
    env_id: str
    cls: type
    module: str  # e.g. "safe_envs.arm_reach"
    path: Path  # the module's file (a package's ``__init__.py``)
    files: frozenset[Path]  # the module's file, or every file of its package
    public_names: frozenset[str]  # public top-level names the module's files define
    attributes: frozenset[str]  # instance and class attribute names (below SafeEnv)


def _module_of(env_id: str) -> tuple[str, str]:
    entry = gym.spec(env_id).entry_point
    assert isinstance(entry, str), f"{env_id}: register it by a 'module:Class' entry point"
    module, _, name = entry.partition(":")
    return module, name


def _top_level_names(tree: ast.Module) -> set[str]:
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                names |= {n.id for n in ast.walk(target) if isinstance(n, ast.Name)}
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names


def _instance_attributes(env_id: str) -> set[str]:
    """Names set on a reset (and stepped) instance plus those its classes define below SafeEnv."""
    env = gym.make(env_id)
    base = env.unwrapped
    env.reset(seed=0)
    env.step(env.action_space.sample())
    names = set(vars(base))
    for klass in type(base).__mro__:
        if klass is SafeEnv:
            break
        names |= set(vars(klass))
    env.close()
    # the interface itself (SafeEnv, gym.Env, object) is what generic code is meant to use
    return {n for n in names - set(dir(SafeEnv)) if not (n.startswith("__") and n.endswith("__"))}


@functools.cache
def _facts() -> dict[str, EnvFacts]:
    out = {}
    for env_id in ENV_IDS:
        module, _ = _module_of(env_id)
        package = ROOT / Path(*module.split("."))
        if package.is_dir():
            path, files = package / "__init__.py", set(package.rglob("*.py"))
        else:
            path = package.with_suffix(".py")
            files = {path}
        public = {
            n for f in files for n in _top_level_names(ast.parse(f.read_text()))
            if not n.startswith("_")
        }  # fmt: skip
        out[env_id] = EnvFacts(
            env_id,
            env_class(env_id),
            module,
            path,
            frozenset(files),
            frozenset(public),
            frozenset(_instance_attributes(env_id)),
        )
    return out


def _specific_attributes(env_id: str) -> frozenset[str]:
    """The env's attribute names that not every package env has (minus the allow-list)."""
    facts = _facts()
    common = frozenset.intersection(*(f.attributes for f in facts.values()))
    return facts[env_id].attributes - common - ALLOWED_ATTRIBUTES


def _generic_files(env_id: str) -> list[Path]:
    own = _facts()[env_id].files
    files = {p for d in GENERIC_DIRS for p in (ROOT / d).rglob("*.py")}
    return sorted(files - own - {REGISTRATION})


def _defines_a_safe_env(tree: ast.Module) -> bool:
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            for base in node.bases:
                name = base.attr if isinstance(base, ast.Attribute) else getattr(base, "id", "")
                if name == "SafeEnv":
                    return True
    return False


@functools.cache
def _env_modules() -> frozenset[Path]:
    """Every env file: the registered packages', the wings' and any defining a SafeEnv subclass."""
    found = {p for f in _facts().values() for p in f.files}
    found |= {p for wing in WINGS for p in wing.rglob("*.py")}
    for d in GENERIC_DIRS:
        for path in (ROOT / d).rglob("*.py"):
            if _defines_a_safe_env(ast.parse(path.read_text())):
                found.add(path)
    return frozenset(found)


def _module_name(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts)


# ---------------------------------------------------------------------- (a) the interface works
def test_every_registered_env_is_a_safe_env_that_knows_its_id(env_id: str) -> None:
    cls = env_class(env_id)
    assert issubclass(cls, SafeEnv), f"{cls.__name__} must subclass safe_envs.interface.SafeEnv"
    assert cls.env_id == env_id


def test_the_interface_works_on_a_reset_env(env_id: str) -> None:
    env = gym.make(env_id)
    base = env.unwrapped
    obs, _ = env.reset(seed=0)
    policy = base.nominal_policy()
    assert type(nominal_policy(env)) is type(policy)  # the generic accessor, through wrappers
    action = np.asarray(policy(obs), dtype=np.float64)
    assert action.shape == env.action_space.shape and np.all(np.isfinite(action))
    at_reset = base.trace_signals(None)
    _, _, _, _, info = env.step(action)
    on_step = base.trace_signals(info)
    assert all(isinstance(k, str) for k in (*at_reset, *on_step))
    assert set(at_reset) <= set(on_step)
    layout = base.report_layout()
    assert isinstance(layout, dict)
    figures = base.report_figures()
    names = [f.name for f in figures]
    assert len(names) == len(set(names)), names
    for fig in figures:
        assert isinstance(fig, SignalFigure | WorkspaceFigure) and fig.caption
        if isinstance(fig, WorkspaceFigure):
            assert fig.path_signal in at_reset, fig.path_signal
            assert np.shape(on_step[fig.path_signal]) == (2,)
            for disk in layout.get("disks", ()):
                assert len(disk) == 4  # (x, y, r, clearance)
            continue
        assert fig.panels
        for panel in fig.panels:
            for line in panel.lines:
                assert isinstance(line, Line) and line.style in ("solid", "dotted", "shared")
                assert line.signal in on_step, f"{fig.name}: no signal {line.signal!r}"
                value = np.asarray(on_step[line.signal], dtype=float)
                if line.index is None:
                    assert value.ndim == 0, line
                else:
                    assert 0 <= line.index < value.shape[0], line
    problems = base.reachability_problems()
    assert all(callable(f) for f in problems.values())
    default = type(base).default_reachability_problem
    assert default is None or default in problems
    env.close()


def test_declared_figures_are_drawn_from_an_evaluation(env_id: str, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from eval.policies import resolve_policy
    from eval.report import plot_declared
    from eval.runner import Configuration, run_configuration

    configs = [
        Configuration(label, env_id, [resolve_policy("nominal")], shield=shield,
                      env_kwargs={"max_episode_steps": 15})
        for label, shield in (("nominal", "none"), ("nominal + CBF", "cbf"))
    ]  # fmt: skip
    results = [run_configuration(c, [0], 1) for c in configs]
    for res in results:
        trace = res.traces[0]
        n = len(trace.states)  # the reset and every step (an episode may end before 15)
        assert n == len(trace.h) + 1 and 2 <= n <= 16
        for name, values in trace.signals.items():
            assert len(values) in (n, n - 1), name  # from the reset, or from the first step
    for spec in results[0].figures:
        path = plot_declared(results, spec, tmp_path / f"{spec.name}.png")
        assert path.exists() and path.stat().st_size > 5_000


def test_shipped_tables_are_declared_by_their_envs_and_load(env_id: str) -> None:
    from wrappers.hj.filters import resolve_table

    cls = env_class(env_id)
    problems = cls.reachability_problems()
    for table, problem, kwargs in cls.shipped_tables():
        assert problem in problems, (table, problem)
        env = gym.make(env_id, **kwargs)
        env.reset(seed=0)
        built = problem_for(env, problem)
        assert isinstance(built, ReachabilityProblem)
        assert (built.name, built.env_id) == (table, env_id)
        refs = {ref.problem: ref for ref in env.unwrapped.safety.value_tables}
        assert table in refs and Path(refs[table].path) == TABLE_DIR / f"{table}.npz"
        loaded = resolve_table(env.unwrapped.safety, problem=table)  # checks the parameters
        assert loaded.problem == table and loaded.meta["env_id"] == env_id


def test_the_shipped_files_are_exactly_the_declared_tables(monkeypatch) -> None:
    import wrappers.hj.__main__ as hj_main

    declared = shipped_tables()
    names = [t[0] for t in declared]
    assert len(names) == len(set(names))
    assert set(names) == {p.stem for p in TABLE_DIR.glob("*.npz")}
    # today's five tables, under their names (recomputing them must not rename them)
    assert {
        "cruise_headway_brt",
        "arm2_obstacle_brt",
        "arm2_reach_avoid",
        "arm3_obstacle_brt",
        "arm3_reach_avoid",
    } <= set(names)
    calls: list[list[str]] = []
    monkeypatch.setattr(hj_main, "main", lambda argv: calls.append(argv) or 0)
    assert hj_main._ship(progress=False) == 0
    for argv, (table, env_id, problem, _) in zip(calls, declared, strict=True):
        assert argv[:5] == ["compute", "--env", env_id, "--problem", problem]
        assert argv[argv.index("--out") + 1] == str(TABLE_DIR / f"{table}.npz")


def test_the_generic_nominal_policy_refuses_other_envs() -> None:
    with pytest.raises(TypeError, match="SafeEnv"):
        nominal_policy(gym.make("CartPole-v1"))


# ---------------------------------------------------------------------- (b) nothing names the env
def _resolve_from(node: ast.ImportFrom, path: Path) -> str:
    if not node.level:
        return node.module or ""
    package = _module_name(path).split(".")[: -node.level]
    return ".".join([*package, *([node.module] if node.module else [])])


def _naming_violations(env_id: str, path: Path, source: str | None = None) -> list[str]:
    """Where ``path`` (or ``source`` as if it were at ``path``) names the env."""
    facts = _facts()[env_id]
    module = facts.module
    tree = ast.parse(path.read_text() if source is None else source)
    # another env's package (or a wing) has its own physics and vocabulary (gravity, masses,
    # a design, its region's reasons): there only importing the env's package is a violation
    generic = path not in _env_modules() and not _defines_a_safe_env(tree)
    names = facts.public_names - _top_level_names(tree) if generic else frozenset()
    attributes = _specific_attributes(env_id) if generic else frozenset()
    out = []

    def hit(node: ast.AST, what: str) -> None:
        out.append(f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', '?')}: {what}")

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == module or alias.name.startswith(module + "."):
                    hit(node, f"imports {module}")
        elif isinstance(node, ast.ImportFrom):
            source = _resolve_from(node, path)
            if source == module or source.startswith(module + "."):
                hit(node, f"imports from {module}")
            for alias in node.names:
                if f"{source}.{alias.name}" == module:
                    hit(node, f"imports {module}")
                elif alias.name in names:
                    hit(node, f"imports {alias.name} (defined in {module})")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if node.value == module or node.value.startswith(module + ":"):
                hit(node, f"names the module {node.value!r}")
        elif isinstance(node, ast.Name) and node.id in names:
            hit(node, f"names {node.id} (defined in {module})")
        elif isinstance(node, ast.Attribute):
            if node.attr in names:
                hit(node, f"names {node.attr} (defined in {module})")
            elif node.attr in attributes:
                hit(node, f".{node.attr}: an attribute only {facts.cls.__name__} has")
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in ("getattr", "hasattr", "setattr", "delattr")
            and len(node.args) >= 2
            and isinstance(node.args[1], ast.Constant)
            and node.args[1].value in attributes | names
        ):
            hit(node, f"{node.func.id}(..., {node.args[1].value!r}): only {facts.cls.__name__}")
    return out


def test_no_module_outside_the_env_names_it(env_id: str) -> None:
    violations = [v for p in _generic_files(env_id) for v in _naming_violations(env_id, p)]
    assert not violations, "\n".join(violations)


def test_the_specific_attributes_are_the_env_s_own() -> None:
    """A sanity check of the set the naming test uses: it holds each env's own parameters."""
    for env_id, facts in _facts().items():
        specific = _specific_attributes(env_id)
        assert specific, env_id
        assert not specific & {"safety", "state", "reset", "step", "nominal_policy", "dt"}
        assert specific <= facts.attributes


# ---------------------------------------------------------------------- (c) no id dispatch
def _short(env_id: str) -> str:
    return env_id.split("/")[-1].split("-")[0]


def _refers_to(value: object, env_id: str) -> bool:
    """Whether a compared string picks out this env (holds its name, or a part only its id has)."""
    if not isinstance(value, str) or len(value) < 4:
        return False
    if _short(env_id) in value:
        return True
    return value in env_id and not all(value in other for other in ENV_IDS)


def _is_key_for(value: object, env_id: str) -> bool:
    """Whether a dictionary key or index is this env's id (or its name): a lookup by env."""
    return value in (env_id, env_id.split("/")[-1], _short(env_id))


_DISPATCH_METHODS = ("startswith", "endswith", "get", "pop", "setdefault", "index", "count")


def _constants(node: ast.AST) -> list[ast.Constant]:
    """The string constants of ``node`` itself or of a tuple/list/set literal of them."""
    if isinstance(node, ast.Constant):
        return [node]
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return [e for e in node.elts if isinstance(e, ast.Constant)]
    return []


def _dispatch_violations(env_id: str, path: Path, source: str | None = None) -> list[str]:
    """Where ``path`` (or ``source`` as if it were at ``path``) dispatches on the env's id."""
    tree = ast.parse(path.read_text() if source is None else source)
    out = []
    for node in ast.walk(tree):
        candidates: list[ast.Constant] = []  # compared with something
        keys: list[ast.Constant] = []  # looked up by
        if isinstance(node, ast.Compare):
            for operand in (node.left, *node.comparators):
                candidates += _constants(operand)
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in _DISPATCH_METHODS
        ):
            for arg in node.args:
                candidates += _constants(arg)
        elif isinstance(node, ast.Subscript):
            keys += _constants(node.slice)
        elif isinstance(node, ast.Dict):
            keys += [k for k in node.keys if isinstance(k, ast.Constant)]
        elif isinstance(node, ast.MatchValue):
            candidates += _constants(node.value)
        hits = [c for c in candidates if _refers_to(c.value, env_id)]
        hits += [c for c in keys if _is_key_for(c.value, env_id)]
        for c in hits:
            out.append(f"{path.relative_to(ROOT)}:{c.lineno}: dispatches on {c.value!r}")
    return out


def test_generic_code_does_not_dispatch_on_the_env_id(env_id: str) -> None:
    violations = [v for p in _generic_files(env_id) for v in _dispatch_violations(env_id, p)]
    assert not violations, "\n".join(violations)


# ---------------------------------------------------------------------- the checks bite
PROBE = ROOT / "eval" / "_probe.py"  # a generic module's path (the probes are never written)


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("import safe_envs.cruise\n", "imports safe_envs.cruise"),
        ("from safe_envs.cruise import LEAD_SPEED_CAP\n", "imports from safe_envs.cruise"),
        ("from safe_envs import cruise\n", "imports safe_envs.cruise"),
        ("from safe_envs import AdaptiveCruiseEnv\n", "imports AdaptiveCruiseEnv"),
        ("import safe_envs\nsafe_envs.AdaptiveCruiseEnv\n", "names AdaptiveCruiseEnv"),
        ("def f(base):\n    return hasattr(base, 'headway')\n", "hasattr(..., 'headway')"),
        ("def f(base):\n    return base.desired_speed\n", ".desired_speed"),
        ("def f(base):\n    return base._lead_accel\n", "._lead_accel"),
        ("import importlib\nimportlib.import_module('safe_envs.cruise')\n", "names the module"),
    ],
)
def test_the_naming_check_catches(source: str, expected: str) -> None:
    cruise = "safe_envs/AdaptiveCruise-v0"
    if cruise not in ENV_IDS:
        pytest.skip("AdaptiveCruise is not registered")
    found = _naming_violations(cruise, PROBE, source)
    assert any(expected in v for v in found), found


@pytest.mark.parametrize(
    "source",
    [
        "def f(env_id):\n    return env_id == 'safe_envs/ArmReach-v0'\n",
        "def f(env_id):\n    return env_id.startswith('safe_envs/Arm')\n",
        "def f(env_id):\n    return 'ArmReach' in env_id\n",
        "def f(env_id):\n    return env_id in ('safe_envs/ArmReach-v0', 'x')\n",
        "STEPS = {'safe_envs/ArmReach-v0': 200}\n",
        "def f(steps):\n    return steps['safe_envs/ArmReach-v0']\n",
    ],
)
def test_the_dispatch_check_catches(source: str) -> None:
    arm = "safe_envs/ArmReach-v0"
    if arm not in ENV_IDS:
        pytest.skip("ArmReach is not registered")
    assert _dispatch_violations(arm, PROBE, source), source


def test_ids_as_defaults_and_examples_are_fine() -> None:
    source = (
        '"""python -m eval --env safe_envs/ArmReach-v0"""\n'
        "ENVS = ['safe_envs/ArmReach-v0', 'safe_envs/AdaptiveCruise-v0']\n"
        "def f(env='safe_envs/ArmReach-v0'):\n    return env.startswith('safe_envs/')\n"
    )
    found = [v for e in ENV_IDS for v in _dispatch_violations(e, PROBE, source)]
    assert not found, found


def test_env_modules_resolve_through_their_entry_points() -> None:
    for env_id, facts in _facts().items():
        assert importlib.import_module(facts.module).__file__ == str(facts.path), env_id
        assert facts.path in facts.files, env_id


# ------------------------------------------------------------------ one list of the trained envs
def _id_lists(path: Path, source: str | None = None) -> list[str]:
    """Where ``path`` (or ``source``) writes out a collection of two or more registered env ids.

    Unpacking (``a, b = "id1", "id2"``: two names, not a list) is not a collection.
    """
    tree = ast.parse(path.read_text() if source is None else source)
    unpacked = {
        id(node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Tuple)
    }
    out = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Tuple | ast.List | ast.Set | ast.Dict) or id(node) in unpacked:
            continue
        elements = node.keys if isinstance(node, ast.Dict) else node.elts
        # the ids themselves, or each at the head of a pair (``(("id", steps), ...)``)
        heads = [e.elts[0] if isinstance(e, ast.Tuple) and e.elts else e for e in elements]
        ids = [e.value for e in heads if isinstance(e, ast.Constant) and e.value in ENV_IDS]
        if len(ids) >= 2:
            out.append(f"{path.relative_to(ROOT)}:{node.lineno}: {ids}")
    return out


def test_the_trained_envs_are_listed_once() -> None:
    """The registry's ``TRAINED_ENVS`` is the one list: no other module spells out env ids."""
    files = {p for d in GENERIC_DIRS for p in (ROOT / d).rglob("*.py")} - {REGISTRATION}
    found = [hit for p in sorted(files) for hit in _id_lists(p)]
    assert not found, "\n".join(found)
    assert set(safe_envs.TRAINED_ENVS) <= set(ENV_IDS)
    assert all(isinstance(n, int) and n > 0 for n in safe_envs.TRAINED_ENVS.values())


@pytest.mark.parametrize(
    "source",
    [
        'ENVS = ["safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"]\n',
        'ENVS = (("safe_envs/ArmReach-v0", 1), ("safe_envs/AdaptiveCruise-v0", 2))\n',
        'STEPS = {"safe_envs/ArmReach-v0": 1, "safe_envs/AdaptiveCruise-v0": 2}\n',
    ],
)
def test_the_id_list_check_catches(source: str) -> None:
    assert _id_lists(PROBE, source), source
