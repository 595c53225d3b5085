"""Filtered env-steps per second: the native vector env and its batched shield against Sync.

    python benchmarks/vector_env.py [--sizes 1 64 1024 4096] [--steps 100] [--seconds 3]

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
with ``reset_mask`` and scaled to ``N``: it resets them one by one).
Actions are uniform random in the action box (an untrained policy: the
shield intervenes often). Columns: filtered env-steps per second of each, and
``native / sync``.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import gymnasium as gym
import numpy as np

import safe_envs
from wrappers import CBFSafetyWrapper, VectorCBFSafetyWrapper

RESET_SAMPLE = 64  # sub-environments whose reset is timed (then scaled to N)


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
    sample = min(n, RESET_SAMPLE) if sample_resets else n
    mask = np.zeros(n, dtype=np.bool_)
    mask[:sample] = True
    start = time.perf_counter()
    envs.reset(options={"reset_mask": mask} if sample < n else None)
    t_reset = (time.perf_counter() - start) * n / sample
    return n * episode / (episode * t_step + t_reset)


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--steps", type=int, default=100, help="timed vector steps per row")
    parser.add_argument("--seconds", type=float, default=3.0, help="time budget of each row")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    ids = [i for i, (_, _, vec) in sorted(safe_envs.ENV_IDS.items()) if vec is not None]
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
