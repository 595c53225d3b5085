"""Every code block of the README works as written.

The ``python`` blocks run, in order and in one namespace (a later block may use
what an earlier one defined, as a reader pasting them would), in a fresh
interpreter. The ``bash`` blocks are long jobs (training, the demo, the test
suites), so they are checked rather than run: every ``make`` target exists in
the Makefile, and every ``python -m MODULE`` command names a module whose
``--help`` lists each option the command passes.
"""

from __future__ import annotations

import functools
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)


def _blocks(language: str) -> list[str]:
    return [body for lang, body in FENCE.findall(README.read_text()) if lang == language]


def _commands(block: str) -> list[list[str]]:
    """The commands of a shell block: continuation lines joined, comments dropped."""
    joined = block.replace("\\\n", " ")
    out = []
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        if words:
            out.append(words)
    return out


def test_the_readme_has_python_and_bash_blocks() -> None:
    assert len(_blocks("python")) >= 2
    assert len(_blocks("bash")) >= 5


def test_every_python_block_runs_as_written(tmp_path: Path) -> None:
    script = "\n\n".join(_blocks("python"))
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"README python blocks failed:\n{proc.stderr[-4000:]}"


@functools.cache
def _help(module: str, subcommand: str | None) -> str:
    args = [sys.executable, "-m", module] + ([subcommand] if subcommand else []) + ["--help"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{' '.join(args[1:])} failed:\n{proc.stderr[-2000:]}"
    return proc.stdout


def _shell_commands() -> list[list[str]]:
    return [cmd for block in _blocks("bash") for cmd in _commands(block)]


def test_every_make_target_of_the_readme_exists() -> None:
    targets = set(re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), re.M))
    used = {cmd[1] for cmd in _shell_commands() if cmd[0] == "make"}
    assert used, "the README names no make target"
    assert used <= targets, f"missing make targets: {sorted(used - targets)}"


@pytest.mark.parametrize(
    "command",
    [c for c in _shell_commands() if c[:2] == ["python", "-m"]],
    ids=lambda c: " ".join(c[2:4]),
)
def test_every_python_command_of_the_readme_takes_its_options(command: list[str]) -> None:
    module = command[2]
    rest = command[3:]
    subcommand = rest[0] if rest and not rest[0].startswith("-") else None
    text = _help(module, subcommand)
    options = {w.split("=")[0] for w in rest if w.startswith("--")}
    unknown = {o for o in options if not re.search(re.escape(o) + r"\b", text)}
    assert not unknown, f"python -m {module}: options not in its --help: {sorted(unknown)}"
