"""A newcomer's first ``make demo``: wall time by stage and the longest silence.

    python benchmarks/first_run.py [--rev HEAD] [--keep DIR] [--target demo]

Clones the repository at ``--rev`` into a temporary folder (``git clone``, as a
newcomer would), runs ``make <target>`` there (the install into a fresh
``.venv``, then the demo) and reads its output as it comes, byte by byte, through
a pseudo-terminal (so that pip and the progress bars write as they would to a
user's terminal). It prints:

* the wall time of each stage, from the first line that opens it: the install
  (until the demo's first line), then the demo's ``[1/4]`` .. ``[4/4]`` stages
  (training, evaluation, the CBF-vs-HJ comparison, the report) and the total;
* the longest silences: the gaps between two writes, with the line before each.

Nothing is timed in the tests; the figures in the docs come from this script
(the machine and the command beside them).
"""

from __future__ import annotations

import argparse
import fcntl
import os
import pty
import re
import select
import shutil
import struct
import subprocess
import sys
import tempfile
import termios
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: a stage opens at the first output line matching its pattern
STAGES = (
    ("install", re.compile(r"^")),
    ("training", re.compile(r"\[1/4\]")),
    ("evaluation", re.compile(r"\[2/4\]")),
    ("CBF vs HJ", re.compile(r"\[3/4\]")),
    ("report", re.compile(r"\[4/4\]")),
)
#: a carriage return or a newline ends a line of the terminal
_LINE_END = re.compile(rb"[\r\n]")


def _run(command: list[str], cwd: Path, echo: bool) -> tuple[int, list[tuple[float, str]]]:
    """Run ``command`` on a pseudo-terminal: its exit code and ``(time, line)`` of each line."""
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", MPLBACKEND="Agg", COLUMNS="120")
    env.pop("VIRTUAL_ENV", None)
    leader, follower = pty.openpty()
    # a terminal of 40 x 120 characters: with no size, progress bars draw nothing
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    proc = subprocess.Popen(command, cwd=cwd, stdout=follower, stderr=follower, env=env)
    os.close(follower)
    lines: list[tuple[float, str]] = []
    pending = b""
    start = time.perf_counter()
    while True:
        ready, _, _ = select.select([leader], [], [], 1.0)
        if not ready:
            if proc.poll() is not None:
                break
            continue
        try:
            chunk = os.read(leader, 65536)
        except OSError:  # the terminal closed: the command ended
            break
        if not chunk:
            break
        now = time.perf_counter() - start
        if echo:
            sys.stdout.buffer.write(chunk)
            sys.stdout.flush()
        pending += chunk
        *complete, pending = _LINE_END.split(pending)
        lines += [(now, part.decode(errors="replace")) for part in complete if part.strip()]
        if pending.strip():  # a partial line (a progress bar) is a write too
            lines.append((now, pending.decode(errors="replace")))
            pending = b""
    os.close(leader)
    return proc.wait(), lines


def _stages(lines: list[tuple[float, str]], total: float) -> list[tuple[str, float]]:
    """``(stage, seconds)`` of each stage that opened, in order."""
    opened = []
    for name, pattern in STAGES:
        at = next((t for t, line in lines if pattern.search(line)), None)
        if at is not None:
            opened.append((name, 0.0 if name == "install" else at))
    ends = [t for _, t in opened[1:]] + [total]
    return [(name, end - t) for (name, t), end in zip(opened, ends, strict=True)]


def _silences(lines: list[tuple[float, str]], most: int) -> list[tuple[float, float, str]]:
    """The ``most`` longest gaps between writes: ``(seconds, at, the line before)``."""
    gaps = [(b[0] - a[0], a[0], a[1].strip()[:100]) for a, b in zip(lines, lines[1:], strict=False)]
    return sorted(gaps, reverse=True)[:most]


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rev", default="HEAD", help="the revision to clone (default: HEAD)")
    p.add_argument(
        "--target", dest="make_target", default="demo", help="the make target (default: demo)"
    )
    p.add_argument("--keep", type=Path, default=None, help="clone into DIR and keep it")
    p.add_argument("--quiet", action="store_true", help="do not echo the command's output")
    args = p.parse_args(argv)
    folder = args.keep or Path(tempfile.mkdtemp(prefix="safe-envs-first-run-"))
    clone = folder / "safe-envs"
    if clone.exists():
        p.error(f"--keep {folder}: {clone} exists already (a first run needs a fresh clone)")
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    subprocess.run(["git", "-C", str(clone), "checkout", "--quiet", args.rev], check=True)
    start = time.perf_counter()
    code, lines = _run(["make", args.make_target], clone, not args.quiet)
    total = time.perf_counter() - start
    print(f"\nmake {args.make_target} in a fresh clone of {args.rev}: exit {code}, {total:.0f} s")
    print(f"{'stage':<12} {'seconds':>8}")
    for name, seconds in _stages(lines, total):
        print(f"{name:<12} {seconds:8.0f}")
    print("longest silences (s, at s, after the line):")
    for gap, at, line in _silences(lines, 5):
        print(f"  {gap:6.1f} at {at:6.0f}  {line}")
    if args.keep is None:
        shutil.rmtree(folder, ignore_errors=True)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
