"""Raw environment speed: steps per second of each registered env (no shield).

    python benchmarks/env_step.py [--steps 20000] [--repeats 5]

Prints a table with the median and p99 of the per-step time over blocks of
steps, and the steps per second the median implies.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import safe_envs


def measure(env_id: str, steps: int, repeats: int) -> tuple[float, float]:
    """Median and p99 of the per-step wall time (s) of the unwrapped env, over blocks."""
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps,) + env.action_space.shape).astype(np.float32)
    per_step = []
    for _ in range(repeats):
        block = 100
        for start in range(0, steps, block):
            t0 = time.perf_counter()
            for a in actions[start : start + block]:
                _, _, terminated, truncated, _ = env.step(a)
                if terminated:
                    env.reset()
            per_step.append((time.perf_counter() - t0) / block)
    arr = np.array(per_step)
    return float(np.median(arr)), float(np.percentile(arr, 99))


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{'environment':30s} {'median us/step':>15s} {'p99 us/step':>12s} {'steps/s':>10s}")
    for env_id in sorted(safe_envs.ENV_IDS):
        med, p99 = measure(env_id, args.steps, args.repeats)
        print(f"{env_id:30s} {med * 1e6:15.1f} {p99 * 1e6:12.1f} {1 / med:10.0f}")


if __name__ == "__main__":
    main()
