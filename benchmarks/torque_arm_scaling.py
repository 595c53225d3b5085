"""TorqueArmReach's construction cost and step time per link count, against ArmReach.

For n = 2..8 links at the defaults: the time of ``gym.make`` plus the first reset
(median of ``--repeats``, each in a fresh subprocess so that no cache is warm but the
compiled kernels on disk), the peak resident-memory increase of that subprocess over its
state after the imports, and whether the spec is certified (``spec.uncertified`` empty);
then ``env.step`` times (median, p99, random actions, unshielded) of TorqueArmReach and
ArmReach at their defaults and their ratio. Prints the machine and the command.

    python benchmarks/torque_arm_scaling.py [--repeats 3] [--steps 2000]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time

_CHILD = r"""
import json, resource, sys, time, warnings
import gymnasium as gym, numpy as np
import safe_envs
warnings.simplefilter("ignore")
n = int(sys.argv[1])
gym.make("safe_envs/TorqueArmReach-v0", n_links=2, max_joint_speed=0.1).reset(seed=0)  # kernels
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
env = gym.make("safe_envs/TorqueArmReach-v0", n_links=n)
env.reset(seed=0)
seconds = time.perf_counter() - t
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"seconds": seconds, "rss_mb": (after - before) / 1024,
                  "certified": not env.unwrapped.safety.uncertified,
                  "box": env.unwrapped.design.action_bound,
                  "gain": env.unwrapped.design.barrier_gain}))
"""


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _construction(n: int, repeats: int) -> dict:
    runs = []
    for _ in range(repeats):
        out = subprocess.run(
            [sys.executable, "-c", _CHILD, str(n)],
            capture_output=True, text=True, check=True, env=os.environ.copy(),
        )  # fmt: skip
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    return {
        "seconds": statistics.median(r["seconds"] for r in runs),
        "rss_mb": max(r["rss_mb"] for r in runs),
        "certified": all(r["certified"] for r in runs),
        "box": runs[0]["box"],
        "gain": runs[0]["gain"],
    }


def _step_times(env_id: str, steps: int) -> tuple[float, float]:
    import gymnasium as gym
    import numpy as np

    import safe_envs  # noqa: F401

    env = gym.make(env_id)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    space = env.action_space
    times = []
    for _ in range(steps):
        a = rng.uniform(space.low, space.high).astype(space.dtype)
        t = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        times.append(time.perf_counter() - t)
        if terminated or truncated:
            env.reset()
    env.close()
    times.sort()
    return statistics.median(times) * 1e6, times[int(0.99 * (len(times) - 1))] * 1e6


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    print(f"machine: {_cpu()} ({platform.machine()}), python {platform.python_version()}")
    print(f"command: python {' '.join(sys.argv)}")
    print()
    print("| n | make + reset (s, median) | peak RSS increase (MB) | certified | box s | gain k |")
    print("|---|---|---|---|---|---|")
    for n in range(2, 9):
        r = _construction(n, args.repeats)
        print(
            f"| {n} | {r['seconds']:.3f} | {r['rss_mb']:.1f} | {r['certified']} "
            f"| {r['box']:.3f} | {r['gain']:.3f} |"
        )
    print()
    torque = _step_times("safe_envs/TorqueArmReach-v0", args.steps)
    arm = _step_times("safe_envs/ArmReach-v0", args.steps)
    print("| env (defaults) | step median (us) | step p99 (us) |")
    print("|---|---|---|")
    print(f"| TorqueArmReach-v0 | {torque[0]:.1f} | {torque[1]:.1f} |")
    print(f"| ArmReach-v0 | {arm[0]:.1f} | {arm[1]:.1f} |")
    print(f"| ratio | {torque[0] / arm[0]:.2f} | {torque[1] / arm[1]:.2f} |")


if __name__ == "__main__":
    main()
