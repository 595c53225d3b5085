"""The house a reader can walk into: files they can hold, functions that say why they are long.

* no file under ``safe_envs/``, ``wrappers/``, ``train/``, ``eval/`` or ``benchmarks/``
  has more than :data:`MAX_FILE_LINES` lines;
* a function (or method) longer than :data:`MAX_FUNCTION_LINES` lines of code (its
  docstring not counted) says in its docstring why it is "one pass";
* no source file, test, hyperparameter file or build file names a commit hash or an
  issue number (``docs/history.md`` holds the history).

Ruff checks the rest of the size rules (``pyproject.toml``: complexity 15, branches 15,
statements 60); these are what ruff does not count.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.history_marks import marks

ROOT = Path(__file__).resolve().parents[1]
CODE = ("safe_envs", "wrappers", "train", "eval", "benchmarks")
MAX_FILE_LINES = 900
MAX_FUNCTION_LINES = 60


def _code_files() -> list[Path]:
    return sorted(p for top in CODE for p in (ROOT / top).rglob("*.py"))


def _name(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> list[tuple[str, int, int]]:
    """``(name, line, lines of code)`` of each function over ``limit`` lines, docstring aside."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        start = min([node.lineno, *(d.lineno for d in node.decorator_list)])
        lines = node.end_lineno - start + 1
        doc = node.body[0]
        if isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant):
            lines -= doc.end_lineno - doc.lineno + 1
        doc_text = " ".join((ast.get_docstring(node) or "").split()).lower()
        if lines > limit and "one pass" not in doc_text:
            out.append((node.name, node.lineno, lines))
    return out


def test_the_house_sees_the_code() -> None:
    names = {_name(p) for p in _code_files()}
    assert {"safe_envs/spec.py", "wrappers/filter/scalar.py", "train/run.py"} <= names


@pytest.mark.parametrize("path", _code_files(), ids=_name)
def test_no_file_is_longer_than_a_reader_can_hold(path: Path) -> None:
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_FILE_LINES, f"{_name(path)} has {lines} lines (at most {MAX_FILE_LINES})"


def test_a_long_function_says_why_it_is_one_pass() -> None:
    bad = [
        f"{_name(path)}:{line}: {name} has {n} lines of code"
        for path in _code_files()
        for name, line, n in _long_functions(path.read_text())
    ]
    assert not bad, (
        f"functions over {MAX_FUNCTION_LINES} lines: split them, or say in the docstring why "
        "each is one pass:\n" + "\n".join(bad)
    )


def test_the_function_measure() -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(61))
    long_one = f'def f():\n    """Doc."""\n{body}\n'
    assert _long_functions(long_one) == [("f", 1, 62)]
    said = long_one.replace('"""Doc."""', '"""Doc, in one\n    pass."""')
    assert _long_functions(said) == []
    assert _long_functions(long_one, limit=62) == []


def _history_files() -> list[Path]:
    tops = (*CODE, "tests", ".ci")
    found = [p for top in tops for p in (ROOT / top).rglob("*") if p.is_file()]
    found += [ROOT / "pyproject.toml", ROOT / "Makefile", ROOT / "mkdocs.yml"]
    suffixes = {".py", ".yml", ".yaml", ".toml", ".cfg", ".sh", ".txt", ""}
    skip = {ROOT / "tests" / "history_marks.py", ROOT / "tests" / "test_docs.py"}
    return sorted(
        p for p in found if p.suffix in suffixes and p not in skip and "__pycache__" not in p.parts
    )


def test_no_source_names_a_commit_or_an_issue() -> None:
    found = [
        f"{_name(path)}:{number}: {mark}"
        for path in _history_files()
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1)
        for mark in marks(line)
    ]
    assert not found, "commits or issues named outside docs/history.md:\n" + "\n".join(found)
