"""The README and every page of the docs site work as written.

* Every ``python`` block runs ON ITS OWN: each in a fresh interpreter, with no state from an
  earlier block (cwd a temporary folder, ``PYTHONPATH`` the repository root, headless SDL and
  matplotlib), parametrized by page and block so that a failure names them; and a page's
  blocks run IN SEQUENCE too, pasted one after another into one interpreter.
* The ``bash`` blocks are long jobs (training, the demo, the test suites), so they are checked
  rather than run: every ``make`` target exists in the Makefile, and every ``python -m MODULE``
  command names a module whose ``--help`` lists each option the command passes.
* ``mkdocs build --strict`` builds the site (the pages, their links and anchors, the API
  reference from the docstrings); skipped, saying why, where mkdocs is not installed.
* The README fits a newcomer (at most 300 lines), and no page but ``docs/history.md`` names a
  commit hash or an issue number, except ``docs/benchmarks.md``'s one line per table naming
  the machine, date and commit it was measured on.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.history_marks import HASH, ISSUE

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
HISTORY = DOCS / "history.md"
BENCHMARKS = DOCS / "benchmarks.md"
PAGES = [README, *sorted(DOCS.rglob("*.md"))]
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)
README_MAX_LINES = 300


def _name(page: Path) -> str:
    return page.relative_to(ROOT).as_posix()


def _blocks(page: Path, language: str) -> list[str]:
    return [body for lang, body in FENCE.findall(page.read_text()) if lang == language]


def _python_blocks() -> list[tuple[Path, int, str]]:
    return [(page, i, body) for page in PAGES for i, body in enumerate(_blocks(page, "python"), 1)]


def _commands(block: str) -> list[list[str]]:
    """The commands of a shell block: continuation lines joined, comments dropped."""
    joined = block.replace("\\\n", " ")
    out = []
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        if words:
            out.append(words)
    return out


def _shell_commands(page: Path) -> list[list[str]]:
    return [cmd for block in _blocks(page, "bash") for cmd in _commands(block)]


def _env() -> dict[str, str]:
    return dict(
        os.environ,
        SDL_VIDEODRIVER="dummy",
        MPLBACKEND="Agg",
        PYTHONPATH=str(ROOT),
        NO_MKDOCS_2_WARNING="1",
    )


def test_the_pages_have_python_and_bash_blocks() -> None:
    assert len(_blocks(README, "python")) >= 2
    assert len(_blocks(README, "bash")) >= 1
    assert len(_python_blocks()) >= 6
    assert sum(len(_blocks(page, "bash")) for page in PAGES) >= 10


@pytest.mark.parametrize(
    ("page", "index", "code"),
    _python_blocks(),
    ids=[f"{_name(page)}-block{i}" for page, i, _ in _python_blocks()],
)
def test_every_python_block_runs_on_its_own(
    page: Path, index: int, code: str, tmp_path: Path
) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, (
        f"{_name(page)}, python block {index}, run alone in a fresh interpreter, failed:\n"
        f"{proc.stderr[-4000:]}"
    )


_SEQUENCED = [page for page in PAGES if len(_blocks(page, "python")) > 1]


@pytest.mark.parametrize("page", _SEQUENCED, ids=_name)
def test_a_page_s_python_blocks_run_in_sequence(page: Path, tmp_path: Path) -> None:
    """Pasted one after another into one interpreter, as a reader going down the page would."""
    blocks = _blocks(page, "python")
    code = "\n".join(
        f"print('--- block {i}', flush=True)\n{body}" for i, body in enumerate(blocks, 1)
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=900,
    )
    reached = re.findall(r"^--- block (\d+)$", proc.stdout, re.M)
    assert proc.returncode == 0, (
        f"{_name(page)}: its {len(blocks)} python blocks in sequence failed in block "
        f"{reached[-1] if reached else '?'}:\n{proc.stderr[-4000:]}"
    )


@functools.cache
def _help(module: str, subcommand: str | None) -> str:
    args = [sys.executable, "-m", module] + ([subcommand] if subcommand else []) + ["--help"]
    proc = subprocess.run(args, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{' '.join(args[1:])} failed:\n{proc.stderr[-2000:]}"
    return proc.stdout


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_every_make_target_exists(page: Path) -> None:
    targets = set(re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), re.M))
    used = {cmd[1] for cmd in _shell_commands(page) if cmd[0] == "make"}
    assert used <= targets, f"{_name(page)}: missing make targets: {sorted(used - targets)}"


def test_the_readme_names_make_targets() -> None:
    assert {"demo", "test"} <= {cmd[1] for cmd in _shell_commands(README) if cmd[0] == "make"}


_PYTHON_COMMANDS = sorted(
    {tuple(cmd) for page in PAGES for cmd in _shell_commands(page) if cmd[:2] == ["python", "-m"]}
)


@pytest.mark.parametrize("command", _PYTHON_COMMANDS, ids=lambda c: " ".join(c[2:4]))
def test_every_python_command_takes_its_options(command: tuple[str, ...]) -> None:
    module = command[2]
    rest = list(command[3:])
    subcommand = rest[0] if rest and not rest[0].startswith("-") else None
    text = _help(module, subcommand)
    options = {w.split("=")[0] for w in rest if w.startswith("--")}
    unknown = {o for o in options if not re.search(re.escape(o) + r"\b", text)}
    assert not unknown, f"python -m {module}: options not in its --help: {sorted(unknown)}"


def test_mkdocs_builds_the_site_strict(tmp_path: Path) -> None:
    if importlib.util.find_spec("mkdocs") is None:
        pytest.skip("mkdocs is not installed (pip install -e '.[docs]')")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
        cwd=ROOT,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stderr[-4000:]}"
    assert (tmp_path / "index.html").exists()
    assert (tmp_path / "api" / "envs" / "index.html").exists()


def test_every_page_is_in_the_nav() -> None:
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = [p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")]
    missing = [
        p
        for p in pages
        if not re.search(rf":\s*{re.escape(p)}\s*$|-\s*{re.escape(p)}\s*$", nav, re.M)
    ]
    assert not missing, f"pages not in mkdocs.yml's nav: {missing}"


def test_the_readme_fits_a_newcomer() -> None:
    lines = len(README.read_text().splitlines())
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines (at most {README_MAX_LINES})"


# benchmarks.md names the commit of each table on one line of this form
_MEASURED = re.compile(r"^\*Measured on .*, \d{4}-\d\d-\d\d, commit `[0-9a-f]{7,40}`.*\*$")


def test_the_hash_and_issue_patterns() -> None:
    text = "on commit 1f9bc7a and `e3c129a`, `9633553`, commit 9633553 and f354349."
    assert HASH.findall(text) == ["1f9bc7a", "e3c129a", "9633553", "9633553", "f354349"]
    harmless_hex = ("1,000,000", "2024-12-14", "#1f9bc7a", "0x1f9bc7a", "deadbeef", "1234567890")
    for harmless in (*harmless_hex, "-3.0517578125e-300"):
        assert not HASH.findall(harmless), harmless
    for issue in ("issue 12", "Issue 11", "issues 11-13", "issues 12-15", "#12", "(issue 13)"):
        assert ISSUE.search(issue), issue
    for harmless in ("an issue with 3 links", "&#8212;", "seed 12", "step #"):
        assert not ISSUE.search(harmless), harmless


@pytest.mark.parametrize("page", [p for p in PAGES if p != HISTORY], ids=_name)
def test_no_commit_hash_or_issue_number_outside_the_history(page: Path) -> None:
    found = []
    for number, line in enumerate(page.read_text().splitlines(), 1):
        if page == BENCHMARKS and _MEASURED.match(line):
            continue
        found += [f"line {number}: {m}" for m in HASH.findall(line) + ISSUE.findall(line)]
    assert not found, f"{_name(page)} names commits or issues (history.md holds them): {found}"


def test_every_benchmark_table_names_its_machine_date_and_commit() -> None:
    lines = BENCHMARKS.read_text().splitlines()
    tables = [
        i
        for i, line in enumerate(lines)
        if line.startswith("|") and not lines[i - 1].startswith("|")
    ]
    assert tables
    for start in tables:
        end = start
        while end < len(lines) and lines[end].startswith("|"):
            end += 1
        after = [line for line in lines[end : end + 3] if line.strip()]
        assert after and _MEASURED.match(after[0]), (
            f"docs/benchmarks.md line {start + 1}: a table without its 'Measured on ...' line"
        )
