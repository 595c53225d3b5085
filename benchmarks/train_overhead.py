"""Training wall time with the CBF shield against without it, same algorithm, seed and steps.

    python benchmarks/train_overhead.py [--steps 20000] [--repeats 3]

For each env, PPO (the default hyperparameters) trains ``--steps`` steps
unshielded and shielded, ``--repeats`` pairs in this one process after one
discarded warm-up pair (the first runs of a process are slower: imports, JIT
caches, page faults); the pairs alternate their order (none first, then cbf
first) so drift cancels. The table gives the median wall time of each, the
ratio of the medians, and the median of the per-pair ratios.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from train.run import RunConfig, run_training

ENVS = ["safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"PPO, {args.steps} steps per run, median of {args.repeats} pairs after a warm-up\n")
    print(
        f"{'env':30s} {'no shield s':>12s} {'CBF shield s':>13s} {'ratio':>7s} {'pair ratio':>12s}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for env in ENVS:
            times: dict[str, list[float]] = {"none": [], "cbf": []}
            for r in range(-1, args.repeats):  # r = -1: the warm-up pair
                order = ("none", "cbf") if r % 2 == 0 else ("cbf", "none")
                for shield in order:
                    cfg = RunConfig(
                        algo="ppo",
                        env=env,
                        n_timesteps=args.steps,
                        seed=0,
                        shield=shield,
                        log_folder=f"{tmp}/{r}",
                        eval_episodes=1,
                    )
                    t0 = time.perf_counter()
                    run_training(cfg)
                    if r >= 0:
                        times[shield].append(time.perf_counter() - t0)
            a, b = np.median(times["none"]), np.median(times["cbf"])
            pairs = np.median(np.array(times["cbf"]) / np.array(times["none"]))
            print(f"{env:30s} {a:12.1f} {b:13.1f} {b / a:7.3f} {pairs:12.3f}")


if __name__ == "__main__":
    main()
