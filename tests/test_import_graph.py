"""The package's modules import one another without a cycle, imports inside functions included.

The graph is built from the syntax tree of every module under ``safe_envs/``,
``wrappers/``, ``train/``, ``eval/`` and ``benchmarks/``: an edge ``a -> b`` for
every ``import b`` / ``from b import ...`` anywhere in ``a`` (at the top, inside a
function), resolved to the modules of this
repository (``from pkg import name`` names the submodule ``pkg.name`` where one
exists, else the package ``pkg``). Importing a submodule runs its package's
``__init__``, so ``a -> pkg.sub`` also means ``a -> pkg`` (but for ``a``'s own
packages, which are initialising when ``a`` runs). Any cycle among the imports
that run fails the test, with its path; an import under ``if TYPE_CHECKING:``
never runs, so it may point back (how a controller module sees its env only as
a type), but it is held to the layers like any other. The layers of
``../design.md`` follow: ``safe_envs`` imports nothing of ``wrappers``,
``train`` or ``eval``; ``wrappers`` nothing of ``train`` or ``eval``;
``train`` nothing of ``eval`` but through public names (``train.sweep`` is the
one module that trains and evaluates).
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("safe_envs", "wrappers", "train", "eval")
SCRIPTS = ("benchmarks",)


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@functools.cache
def _modules() -> dict[str, Path]:
    out = {}
    for top in (*PACKAGES, *SCRIPTS):
        for path in (ROOT / top).rglob("*.py"):
            out[_module_name(path)] = path
    return out


def _is_package(name: str) -> bool:
    path = _modules().get(name)
    return path is not None and path.name == "__init__.py"


def _resolve(node: ast.ImportFrom, module: str) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".")
    if not _is_package(module):
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _targets(name: str) -> set[str]:
    """``name`` and the packages whose ``__init__`` importing it runs (repository modules)."""
    modules = _modules()
    parts = name.split(".")
    return {".".join(parts[:i]) for i in range(1, len(parts) + 1)} & set(modules)


def _type_checking_imports(tree: ast.Module) -> set[ast.AST]:
    """The import nodes under ``if TYPE_CHECKING:`` (they run only for a type checker)."""
    out: set[ast.AST] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in (
            "TYPE_CHECKING",
            "typing.TYPE_CHECKING",
        ):
            for stmt in node.body:
                out |= {n for n in ast.walk(stmt) if isinstance(n, (ast.Import, ast.ImportFrom))}
    return out


@functools.cache
def _graph(runtime: bool = False) -> dict[str, frozenset[str]]:
    """``module -> the modules it imports``; ``runtime``: only the imports that run."""
    modules = _modules()
    graph: dict[str, frozenset[str]] = {}
    for module, path in modules.items():
        edges: set[str] = set()
        tree = ast.parse(path.read_text(), str(path))
        skip = _type_checking_imports(tree) if runtime else set()
        for node in ast.walk(tree):
            if node in skip:
                continue
            if isinstance(node, ast.Import):
                for alias in node.names:
                    edges |= _targets(alias.name)
            elif isinstance(node, ast.ImportFrom):
                source = _resolve(node, module)
                edges |= _targets(source)
                for alias in node.names:
                    edges |= _targets(f"{source}.{alias.name}") - _targets(source) - {source}
        # a module's own packages are initialising already when it runs: importing a sibling
        # (``from safe_envs.errors import ...`` in ``safe_envs.cruise``) is no edge back to them
        parts = module.split(".")
        edges -= {".".join(parts[:i]) for i in range(1, len(parts) + 1)}
        graph[module] = frozenset(edges)
    return graph


def _cycles(graph: dict[str, frozenset[str]]) -> list[list[str]]:
    """One cycle per strongly connected component with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [_a_cycle(graph, set(c)) for c in components]


def _a_cycle(graph: dict[str, frozenset[str]], component: set[str]) -> list[str]:
    """A shortest cycle through the component's smallest module (breadth-first)."""
    start = min(component)
    parents: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & component):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(parents[path[-1]])
                    return [*reversed(path), start]
                if w not in parents:
                    parents[w] = v
                    nxt.append(w)
        frontier = nxt
    return sorted(component)


def test_the_graph_sees_the_package() -> None:
    graph = _graph()
    assert "safe_envs.spec" in graph and "wrappers" in graph and "train.run" in graph
    assert "safe_envs" in graph["wrappers.gym_wrapper"] | graph["wrappers.filter"] or any(
        m.startswith("safe_envs") for m in graph["wrappers.gym_wrapper"]
    )


def test_there_is_no_import_cycle() -> None:
    cycles = _cycles(_graph(runtime=True))
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize(
    ("lower", "higher"),
    [("safe_envs", "wrappers"), ("safe_envs", "train"), ("safe_envs", "eval"),
     ("wrappers", "train"), ("wrappers", "eval")],
)  # fmt: skip
def test_a_lower_layer_imports_no_higher_one(lower: str, higher: str) -> None:
    bad = [
        f"{m} -> {t}"
        for m, targets in _graph().items()
        if m.split(".")[0] == lower
        for t in targets
        if t.split(".")[0] == higher
    ]
    assert not bad, "\n".join(bad)


def test_type_only_imports_are_no_runtime_edges() -> None:
    tree = ast.parse(
        "from typing import TYPE_CHECKING\nimport a\nif TYPE_CHECKING:\n    from b import c\n"
    )
    skipped = _type_checking_imports(tree)
    assert [type(n).__name__ for n in skipped] == ["ImportFrom"]
    assert next(iter(skipped)).module == "b"  # type: ignore[attr-defined]


def test_the_cycle_finder_finds_a_cycle() -> None:
    graph = {"a": frozenset({"b"}), "b": frozenset({"c"}), "c": frozenset({"a"}), "d": frozenset()}
    assert _cycles(graph) == [["a", "b", "c", "a"]]
    assert _cycles({"a": frozenset({"b"}), "b": frozenset()}) == []


def _imported_names(path: Path) -> list[tuple[str, str, int]]:
    """``(module, name, line)`` of every ``from module import name`` in ``path``."""
    module = _module_name(path)
    return [
        (_resolve(node, module), alias.name, node.lineno)
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.ImportFrom)
        for alias in node.names
    ]


def test_no_module_imports_another_package_s_private_names() -> None:
    bad = [
        f"{_module_name(path)}:{line}: {source}.{name}"
        for module, path in _modules().items()
        for source, name, line in _imported_names(path)
        if name.startswith("_")
        and source.split(".")[0] in PACKAGES
        and source.split(".")[0] != module.split(".")[0]
    ]
    assert not bad, "\n".join(bad)


def test_only_the_sweep_reaches_up_from_train_to_eval() -> None:
    """``train.sweep`` trains and then evaluates (through eval's public functions); no other."""
    bad = [
        f"{m} -> {t}"
        for m, targets in _graph().items()
        if m.startswith("train") and m != "train.sweep"
        for t in targets
        if t.split(".")[0] == "eval"
    ]
    assert not bad, "\n".join(bad)


def _env_packages() -> list[str]:
    return sorted(
        m
        for m in _modules()
        if m.count(".") == 1
        and m.startswith("safe_envs.")
        and _is_package(m)
        and m != "safe_envs.arms"
        and f"{m}.env" in _modules()
    )


def test_the_env_packages_are_seen() -> None:
    names = {p.split(".")[1] for p in _env_packages()}
    assert {"arm_reach", "torque_arm", "cruise", "stepping_stones"} <= names


@pytest.mark.parametrize("package", _env_packages())
def test_an_env_package_imports_run_one_way(package: str) -> None:
    """``params`` first, the env and its vector env last; what runs never points back.

    ``params`` imports no other module of its package; only the vector env (and the
    package's ``__init__``) imports the env when it runs, and nothing imports the vector
    env but the ``__init__``; the nominal controllers and the reachability problems see
    the env only as a type.
    """
    graph = _graph(runtime=True)
    inside = [m for m in graph if m.startswith(package + ".")]
    bad = [f"{package}.params -> {t}" for t in graph.get(f"{package}.params", ()) if t in inside]
    for m in inside:
        for t in graph[m]:
            if t == f"{package}.env" and m != f"{package}.vector":
                bad.append(f"{m} -> {t} (only the vector env runs the env's module)")
            if t == f"{package}.vector":
                bad.append(f"{m} -> {t} (the vector env comes last)")
    assert not bad, "\n".join(bad)
