"""Raw environment speed: steps per second of each registered env (no shield).

    python benchmarks/env_step.py [--steps 20000] [--repeats 3] [--reference ENV_ID]
    python benchmarks/env_step.py --compare REV [--rounds 5]

Prints a table with the median and p99 of the per-step time over blocks of
steps, the steps per second the median implies and each median as a multiple of
the reference env's (``--reference``, ArmReach by default). The envs take turns:
each of ``--repeats`` rounds runs ``--steps`` steps of every env (after one
untimed block), so all of them see the same machine load.

``--compare REV`` times the code of git revision ``REV`` (extracted with
``git archive`` into a temporary folder) against the working tree's code in the
same run: two worker processes, one importing each version, take turns
(``--rounds`` rounds of ``--steps`` steps per env each), so both see the same
machine load. Per env it prints both medians of the raw step and their ratio,
and the same for one :meth:`~wrappers.filter.SafetyFilter.filter` call on the
states of the rollout (random proposals), whose cost should not change.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BLOCK = 100  # steps per timed block


def measure(env_ids: list[str], steps: int, repeats: int) -> dict[str, tuple[float, float]]:
    """Median and p99 of the per-step wall time (s) of each unwrapped env, over blocks.

    ``repeats`` rounds, each running ``steps`` steps of every env in turn.
    """
    blocks: dict[str, list[float]] = {env_id: [] for env_id in env_ids}
    for _ in range(repeats):
        for env_id in env_ids:
            blocks[env_id] += _step_blocks(env_id, steps)
    return {
        env_id: (float(np.median(arr)), float(np.percentile(arr, 99)))
        for env_id, arr in ((k, np.array(v)) for k, v in blocks.items())
    }


def _step_blocks(env_id: str, steps: int, seed: int = 0) -> list[float]:
    """Per-step wall time (s) of each block of ``BLOCK`` steps, random actions, resets on ends."""
    import safe_envs  # noqa: F401  (registers the envs; a worker's version, see _worker)

    env = gym.make(env_id).unwrapped
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(steps,) + env.action_space.shape).astype(np.float32)
    for a in actions[:BLOCK]:  # untimed: the first calls load compiled code
        if env.step(a)[2]:
            env.reset()
    per_step = []
    clock = time.perf_counter
    for start in range(0, steps, BLOCK):
        t0 = clock()
        for a in actions[start : start + BLOCK]:
            _, _, terminated, _, _ = env.step(a)
            if terminated:
                env.reset()
        per_step.append((clock() - t0) / BLOCK)
    return per_step


def _filter_blocks(env_id: str, calls: int, seed: int = 0) -> list[float]:
    """Per-call wall time (s) of ``SafetyFilter.filter`` over blocks, on a shielded rollout."""
    from wrappers import SafetyFilter

    env = gym.make(env_id).unwrapped
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    shield = SafetyFilter(env.safety)
    items = []
    while len(items) < calls:
        x = env.state
        u = rng.uniform(-1, 1, env.action_space.shape)
        items.append((x, u))
        _, _, terminated, truncated, _ = env.step(shield.filter(x, u).action)
        if terminated or truncated or len(items) % 300 == 0:
            env.reset()
            if env.safety is not shield.spec:
                shield = SafetyFilter(env.safety)
    per_call = []
    clock = time.perf_counter
    for start in range(0, calls, BLOCK):
        t0 = clock()
        for x, u in items[start : start + BLOCK]:
            shield.filter(x, u)
        per_call.append((clock() - t0) / BLOCK)
    return per_call


def _worker(path: str) -> None:
    """Serve timing requests (one JSON line each) with the code under ``path``."""
    sys.path.insert(0, path)  # before the editable install's finder, which comes last
    import safe_envs as envs_here  # the version under ``path``

    hello = {"safe_envs": envs_here.__file__, "env_ids": sorted(envs_here.ENV_IDS)}
    print(json.dumps(hello), flush=True)
    for line in sys.stdin:
        req = json.loads(line)
        if req["what"] == "step":
            out = _step_blocks(req["env"], req["n"])
        else:
            out = _filter_blocks(req["env"], req["n"])
        print(json.dumps(out), flush=True)


class _Worker:
    """A worker process importing the package from one folder."""

    def __init__(self, path: Path) -> None:
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--worker", str(path)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=path,
            env=env,
        )
        hello = json.loads(self._read())
        self.origin, self.env_ids = hello["safe_envs"], hello["env_ids"]

    def _read(self) -> str:
        line = self.proc.stdout.readline()  # type: ignore[union-attr]
        if not line:
            raise RuntimeError(f"the worker in {self.proc.args[-1]} died")
        return line

    def ask(self, what: str, env_id: str, n: int) -> list[float]:
        self.proc.stdin.write(json.dumps({"what": what, "env": env_id, "n": n}) + "\n")  # type: ignore[union-attr]
        self.proc.stdin.flush()  # type: ignore[union-attr]
        return json.loads(self._read())

    def close(self) -> None:
        self.proc.stdin.close()  # type: ignore[union-attr]
        self.proc.wait()


def _extract(rev: str, folder: Path) -> str:
    """Write revision ``rev``'s tree into ``folder``; return its full commit id."""
    commit = subprocess.run(
        ["git", "rev-parse", "--verify", f"{rev}^{{commit}}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    if commit.returncode != 0:
        raise SystemExit(f"--compare {rev!r}: not a git revision ({commit.stderr.strip()})")
    archive = folder / "rev.tar"
    subprocess.run(
        ["git", "archive", "--format=tar", "-o", str(archive), commit.stdout.strip()],
        cwd=ROOT,
        check=True,
    )
    with tarfile.open(archive) as tar:
        tar.extractall(folder / "tree", filter="data")
    return commit.stdout.strip()


def compare(rev: str, steps: int, rounds: int) -> None:
    """Time ``rev`` and the working tree alternately; print medians and ratios."""
    import safe_envs

    with tempfile.TemporaryDirectory(prefix="env_step_rev_") as tmp:
        commit = _extract(rev, Path(tmp))
        old, new = _Worker(Path(tmp) / "tree"), _Worker(ROOT)
        try:
            print(f"{rev} = {commit[:12]} ({old.origin}) against the working tree ({new.origin})")
            print(f"{rounds} alternating rounds of {steps} steps (calls) per env and version\n")
            header = (
                f"{'environment':30s} {'what':7s} {'REV us':>8s} {'now us':>8s} {'REV/now':>8s}"
            )
            print(header)
            print("-" * len(header))
            both = [i for i in sorted(safe_envs.ENV_IDS) if i in old.env_ids]
            for env_id in both:
                for what in ("step", "filter"):
                    times: dict[str, list[float]] = {"old": [], "new": []}
                    for _ in range(rounds):
                        times["old"] += old.ask(what, env_id, steps)
                        times["new"] += new.ask(what, env_id, steps)
                    a, b = np.median(times["old"]), np.median(times["new"])
                    print(f"{env_id:30s} {what:7s} {a * 1e6:8.1f} {b * 1e6:8.1f} {a / b:8.2f}")
            missing = sorted(set(safe_envs.ENV_IDS) - set(both))
            if missing:
                print(f"\nnot registered at {rev}: {', '.join(missing)}")
        finally:
            old.close()
            new.close()


def main() -> None:
    """Print the table."""
    if len(sys.argv) == 3 and sys.argv[1] == "--worker":
        _worker(sys.argv[2])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--compare", metavar="REV", help="time git revision REV against now")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds (--compare)")
    parser.add_argument(
        "--reference",
        default="safe_envs/ArmReach-v0",
        help="the env whose median the ratio column divides by",
    )
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    import safe_envs

    if args.compare:
        compare(args.compare, args.steps, args.rounds)
        return
    env_ids = sorted(safe_envs.ENV_IDS)
    if args.reference not in env_ids:
        raise SystemExit(f"--reference {args.reference!r}: not one of {', '.join(env_ids)}")
    times = measure(env_ids, args.steps, args.repeats)
    ref_med, ref_p99 = times[args.reference]
    short = args.reference.split("/")[-1].removesuffix("-v0")
    print(
        f"{'environment':30s} {'median us/step':>15s} {'p99 us/step':>12s} {'steps/s':>10s} "
        f"{'x ' + short:>12s}"
    )
    for env_id, (med, p99) in times.items():
        print(
            f"{env_id:30s} {med * 1e6:15.1f} {p99 * 1e6:12.1f} {1 / med:10.0f} "
            f"{med / ref_med:12.2f}"
        )
    print(f"\n(x {short}: the median step as a multiple of {args.reference}'s, the same run)")
    for env_id, (med, p99) in times.items():
        if env_id != args.reference:
            name = env_id.split("/")[-1].removesuffix("-v0")
            print(f"{name} / {short}: median {med / ref_med:.2f}, p99 {p99 / ref_p99:.2f}")


if __name__ == "__main__":
    main()
