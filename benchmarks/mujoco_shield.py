"""The shield's cost on a MuJoCo robot: PandaReach's shielded step against bare ``mj_step``.

    python benchmarks/mujoco_shield.py [--steps 2000] [--repeats 3]

Times, in one run and taking turns (each of ``--repeats`` rounds runs ``--steps`` steps
of each): MuJoCo's bare ``mj_step`` over the env's frame skip on the same model; the
env's step (that plus MuJoCo's distances for the cost); the shield's filter call alone
(the spec's rows from the engine, then the QP); and the shielded env step. Actions come
from the nominal controller (computed outside the timed calls). Prints the median and
p99 per step over blocks of 50 steps and each median as a multiple of bare ``mj_step``.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import mujoco
import numpy as np

import safe_envs  # noqa: F401
from wrappers import CBFSafetyWrapper

BLOCK = 50


def _blocks(step, actions: list[np.ndarray]) -> list[float]:
    times = []
    for start in range(0, len(actions) - BLOCK + 1, BLOCK):
        t0 = time.perf_counter()
        for a in actions[start : start + BLOCK]:
            step(a)
        times.append((time.perf_counter() - t0) / BLOCK)
    return times


def time_shield(argv: list[str] | None = None) -> None:
    """Print the table (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    env = gym.make("safe_envs/PandaReach-v0").unwrapped
    shielded = CBFSafetyWrapper(env, report_solve_time=False)
    shielded.reset(seed=0)
    nominal = env.nominal_policy()
    actions = []
    for _ in range(args.steps):  # a rollout's actions, recorded once
        a = nominal(None)
        actions.append(a)
        shielded.step(a)
    model, data = env.mj_model, mujoco.MjData(env.mj_model)
    data.qpos[:] = env.mj_data.qpos
    results: dict[str, list[float]] = {k: [] for k in ("mj_step", "env", "filter", "shielded")}

    def bare(a: np.ndarray) -> None:
        data.ctrl[:] = a
        mujoco.mj_step(model, data, nstep=env.frame_skip)

    def filt(a: np.ndarray) -> None:
        shielded.filter.filter(env.state, a)

    for _ in range(args.repeats):
        env.reset(seed=0)
        results["mj_step"] += _blocks(bare, actions)
        results["env"] += _blocks(env.step, actions)
        shielded.reset(seed=0)
        results["filter"] += _blocks(filt, actions)
        results["shielded"] += _blocks(shielded.step, actions)
    base = float(np.median(results["mj_step"]))
    rows = len(env.safety.barriers)
    print(f"PandaReach-v0: {rows} barrier rows, frame_skip {env.frame_skip}, "
          f"{args.repeats} x {args.steps} steps, blocks of {BLOCK}")  # fmt: skip
    print(f"{'what':<10} {'median (us)':>12} {'p99 (us)':>10} {'x mj_step':>10}")
    for name, times in results.items():
        med, p99 = float(np.median(times)), float(np.percentile(times, 99))
        print(f"{name:<10} {med * 1e6:12.1f} {p99 * 1e6:10.1f} {med / base:10.1f}")


if __name__ == "__main__":
    time_shield()
