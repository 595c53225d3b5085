"""Filtered env-steps per second: the native vector env and its batched shield against Sync.

    python benchmarks/vector_env.py [--sizes 1 64 1024 4096] [--steps 100] [--seconds 3]
                                    [--env ID ...]
    python benchmarks/vector_env.py --compare-filter REV [--rounds 5] [--sizes 4096]

For each env with a native vector env (``safe_envs.ENV_IDS``' third entry) and
each batch size ``N``, in one run:

* ``sync``: ``gym.make_vec(id, N, vectorization_mode="sync",
  wrappers=[CBFSafetyWrapper])``, one filter call and one single-env step per
  sub-environment (what a user had before the native vector envs);
* ``native``: :class:`~wrappers.gym_wrapper.VectorCBFSafetyWrapper` on
  ``gym.make_vec(id, N)`` (the native vector env), one ``filter_batch`` call
  and one batched step for all ``N``;
* ``raw``: the native vector env alone (no shield).

Each figure is an episode's average: ``N E / (E t_step + t_reset)`` with ``E``
the registered episode length, ``t_step`` the mean time of one vector step
(``--steps`` steps, or ``--seconds``, at least 3, inside one episode) and
``t_reset`` the time to reset all ``N`` sub-environments, since every
sub-environment resets once per episode (for ``sync`` timed on up to 64 of them
with ``reset_mask`` and scaled to ``N``: it resets them one by one; the same for
a native env whose 64-reset scaled to ``N`` would take over 10 s: its resets
run one sub-environment at a time too). Actions are uniform random in the
action box (an untrained policy: the shield intervenes often). Columns:
filtered env-steps per second of each, and ``native / sync``.

``--compare-filter REV`` measures AdaptiveCruise's native filtered step at
each ``--sizes`` ``N`` (as above) against ``filter_batch`` of git revision
``REV`` (extracted with ``git archive``, as ``benchmarks/env_step.py
--compare`` does, and imported by a worker process) on ``N`` states of a
shielded native rollout with uniform random proposals (what
``benchmarks/filter_latency.py --batch N`` times), the two taking turns for
``--rounds`` rounds, and this tree's ``filter_batch`` on the same states: the
ratio ``native filtered steps/s / REV filter_batch states/s`` scales a
``filter_batch`` figure measured on another machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

import safe_envs
from wrappers import CBFSafetyWrapper, VectorCBFSafetyWrapper

RESET_SAMPLE = 64  # sub-environments whose reset is timed (then scaled to N)
FULL_RESET_LIMIT = 10.0  # s: a native reset of all N estimated longer is timed on the sample
CRUISE = "safe_envs/AdaptiveCruise-v0"


def _throughput(
    envs: gym.vector.VectorEnv, n: int, steps: int, seconds: float, sample_resets: bool
) -> float:
    """Episode-averaged env-steps per second (module docstring)."""
    episode = gym.spec(envs.unwrapped.spec.id).max_episode_steps  # type: ignore[union-attr]
    rng = np.random.default_rng(0)
    space = envs.single_action_space
    actions = rng.uniform(space.low, space.high, (8, n, *space.shape)).astype(np.float32)
    envs.reset(seed=0)
    envs.step(actions[0])  # warm up (first calls build caches)
    limit = min(steps, episode - 2)
    done = 0
    start = time.perf_counter()
    while done < limit:
        envs.step(actions[done % 8])
        done += 1
        if done >= 3 and time.perf_counter() - start > seconds:
            break
    t_step = (time.perf_counter() - start) / done
    return n * episode / (episode * t_step + _reset_time(envs, n, sample_resets))


def _reset_time(envs: gym.vector.VectorEnv, n: int, sample_resets: bool) -> float:
    """Seconds to reset all ``n`` sub-environments (module docstring: sampled where slow)."""
    sample = min(n, RESET_SAMPLE)
    mask = np.zeros(n, dtype=np.bool_)
    mask[:sample] = True
    start = time.perf_counter()
    envs.reset(options={"reset_mask": mask} if sample < n else None)
    t_sample = time.perf_counter() - start
    if sample == n or sample_resets or t_sample * n / sample > FULL_RESET_LIMIT:
        return t_sample * n / sample
    start = time.perf_counter()
    envs.reset()
    return time.perf_counter() - start


#: the worker serving ``filter_batch`` timings with the code of another revision: run with
#: ``python -c`` so that nothing of this tree is imported before its folder leads ``sys.path``
_FILTER_WORKER = """
import json, sys, time
sys.path.insert(0, sys.argv[1])  # before the editable install's finder, which comes last
import gymnasium as gym
import numpy as np
import safe_envs
from wrappers import SafetyFilter

X, U = np.load(sys.argv[2]), np.load(sys.argv[3])
f = SafetyFilter(gym.make(sys.argv[4]).unwrapped.safety)
f.filter_batch(X, U)  # warm up
print(json.dumps({"safe_envs": safe_envs.__file__}), flush=True)
for line in sys.stdin:
    times = []
    for _ in range(json.loads(line)["batches"]):
        t0 = time.perf_counter()
        f.filter_batch(X, U)
        times.append(time.perf_counter() - t0)
    print(json.dumps(times), flush=True)
"""


def _rollout_states(n: int) -> np.ndarray:
    """``n`` AdaptiveCruise states, 50 shielded steps into random-action episodes."""
    envs = VectorCBFSafetyWrapper(gym.make_vec(CRUISE, n))
    envs.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(50):
        envs.step(rng.uniform(-1, 1, (n, 1)))
    return envs.unwrapped.states


def compare_filter(rev: str, sizes: list[int], rounds: int, steps: int, seconds: float) -> None:
    """The native filtered step against ``rev``'s ``filter_batch``, alternating (docstring)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from env_step import _extract

    from wrappers import SafetyFilter

    print(f"AdaptiveCruise-v0, {os.cpu_count()} CPUs, {rounds} alternating rounds\n")
    header = (
        f"{'N':>5s} {rev + ' filter_batch':>22s} {'filter_batch now':>17s} "
        f"{'native filtered':>16s} {'native / ' + rev:>18s}"
    )
    print(header + "\n" + "-" * len(header), flush=True)
    with tempfile.TemporaryDirectory(prefix="vector_env_rev_") as tmp:
        commit = _extract(rev, Path(tmp))
        for n in sizes:
            X = _rollout_states(n)
            U = np.random.default_rng(0).uniform(-1, 1, (n, 1))
            np.save(f"{tmp}/X.npy", X)
            np.save(f"{tmp}/U.npy", U)
            env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
            tree, files = f"{tmp}/tree", [f"{tmp}/X.npy", f"{tmp}/U.npy"]
            worker = subprocess.Popen(
                [sys.executable, "-c", _FILTER_WORKER, tree, *files, CRUISE],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=tree, env=env,
            )  # fmt: skip
            origin = json.loads(worker.stdout.readline())["safe_envs"]  # type: ignore[union-attr]
            here = SafetyFilter(gym.make(CRUISE).unwrapped.safety)
            here.filter_batch(X, U)
            native = VectorCBFSafetyWrapper(gym.make_vec(CRUISE, n))
            old_t: list[float] = []
            now_t: list[float] = []
            rates: list[float] = []
            for _ in range(rounds):
                worker.stdin.write(json.dumps({"batches": 20}) + "\n")  # type: ignore[union-attr]
                worker.stdin.flush()  # type: ignore[union-attr]
                old_t += json.loads(worker.stdout.readline())  # type: ignore[union-attr]
                for _ in range(20):
                    t0 = time.perf_counter()
                    here.filter_batch(X, U)
                    now_t.append(time.perf_counter() - t0)
                rates.append(_throughput(native, n, steps, seconds, False))
            worker.stdin.close()  # type: ignore[union-attr]
            worker.wait()
            old_rate = n / float(np.median(old_t))
            now_rate = n / float(np.median(now_t))
            rate = float(np.median(rates))
            print(
                f"{n:5d} {old_rate:22,.0f} {now_rate:17,.0f} {rate:16,.0f} {rate / old_rate:18.3f}",
                flush=True,
            )
        print(f"\n{rev} = {commit[:12]} ({origin}); states/s and episode-averaged filtered steps/s")


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--steps", type=int, default=100, help="timed vector steps per row")
    parser.add_argument("--seconds", type=float, default=3.0, help="time budget of each row")
    parser.add_argument("--env", action="append", help="env id (repeatable; default: all native)")
    parser.add_argument("--compare-filter", metavar="REV", help="AdaptiveCruise against REV")
    parser.add_argument("--rounds", type=int, default=5, help="rounds of --compare-filter")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    if args.compare_filter:
        compare_filter(args.compare_filter, args.sizes, args.rounds, args.steps, args.seconds)
        return
    ids = [i for i, (_, _, vec) in sorted(safe_envs.ENV_IDS.items()) if vec is not None]
    if args.env:
        unknown = sorted(set(args.env) - set(ids))
        if unknown:
            parser.error(f"--env {unknown}: not an env with a native vector env ({ids})")
        ids = [i for i in ids if i in args.env]
    print(f"filtered env-steps per second, {os.cpu_count()} CPUs, random actions, cbf shield\n")
    header = (
        f"{'env':28s} {'N':>5s} {'sync':>12s} {'native':>12s} {'native/sync':>12s} "
        f"{'raw native':>12s}"
    )
    print(header)
    print("-" * len(header))
    for env_id in ids:
        for n in args.sizes:
            sync = gym.make_vec(env_id, n, vectorization_mode="sync", wrappers=[CBFSafetyWrapper])
            s = _throughput(sync, n, args.steps, args.seconds, True)
            sync.close()
            raw = gym.make_vec(env_id, n, vectorization_mode="vector_entry_point")
            native = VectorCBFSafetyWrapper(raw)
            f = _throughput(native, n, args.steps, args.seconds, False)
            r = _throughput(raw, n, args.steps, args.seconds, False)
            native.close()
            name = env_id.split("/")[-1]
            print(f"{name:28s} {n:5d} {s:12,.0f} {f:12,.0f} {f / s:12.1f} {r:12,.0f}", flush=True)


if __name__ == "__main__":
    main()
