"""HJ reachability: offline table time and online filter latency, against CBF and the raw step.

    python benchmarks/hj.py [--calls 20000] [--no-offline]

Offline: solve the default AdaptiveCruise headway BRT (the shipped table's
grid, horizon and accuracy) with ``hj_reachability`` (JAX; the first solve
includes JIT compilation, so the table reports both the first and a second
solve). Online: (state, proposal) pairs are recorded from rollouts of the
nominal policy and of a random policy behind the HJ switch on AdaptiveCruise
with a hard-braking lead, then every call of each filter is timed on its own:
median and p99 per call (µs), the fraction that intervened, and the ratio of
the median to the median raw ``env.step`` measured in the same process.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import safe_envs  # noqa: F401
from wrappers import SafetyFilter
from wrappers.hj.filters import HJBarrierFilter, HJSwitchFilter, resolve_table

ENV = "safe_envs/AdaptiveCruise-v0"


def record(calls: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    env = gym.make(ENV, lead_profile="hard_braking")
    spec = env.unwrapped.safety
    shield = HJSwitchFilter(spec, resolve_table(spec))
    nominal = env.unwrapped.nominal_policy()
    rng = np.random.default_rng(seed)
    out: list[tuple[np.ndarray, np.ndarray]] = []
    episode = 0
    while len(out) < calls:
        obs, _ = env.reset(seed=seed + episode)
        use_random = episode % 2 == 1
        episode += 1
        while len(out) < calls:
            x = env.unwrapped.state
            u = rng.uniform(-1, 1, 1) if use_random else np.asarray(nominal(obs), np.float64)
            out.append((x, u))
            obs, _, terminated, truncated, _ = env.step(shield.filter(x, u).action)
            if terminated or truncated:
                break
    return out


def time_calls(fn, pairs) -> tuple[np.ndarray, float]:
    times, intervened = np.empty(len(pairs)), 0
    for i, (x, u) in enumerate(pairs):
        t0 = time.perf_counter()
        res = fn(x, u)
        times[i] = time.perf_counter() - t0
        intervened += res.intervened
    return times * 1e6, intervened / len(pairs)


def raw_step(steps: int) -> np.ndarray:
    env = gym.make(ENV).unwrapped
    env.reset(seed=0)
    times = np.empty(steps)
    for i in range(steps):
        t0 = time.perf_counter()
        _, _, term, _, _ = env.step(np.array([0.0], dtype=np.float32))
        times[i] = time.perf_counter() - t0
        if term:
            env.reset(seed=i)
    return times * 1e6


def offline() -> None:
    from safe_envs.reachability import problem_for
    from wrappers.hj.compute import solve_problem

    env = gym.make(ENV)
    shipped = resolve_table(env.unwrapped.safety)
    shape = tuple(shipped.meta["shape"])
    horizon, accuracy = shipped.meta["horizon_s"], shipped.meta["accuracy"]
    print(f"offline: AdaptiveCruise headway BRT, grid {shape}, horizon {horizon} s, {accuracy}")
    for label in ("first solve (with JIT)", "second solve"):
        t0 = time.perf_counter()
        problem = problem_for(env, shape=shape, horizon=horizon)  # the env's default
        solve_problem(problem, accuracy, progress=False)
        print(f"  {label:24s} {time.perf_counter() - t0:7.1f} s")
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--no-offline", dest="offline", action="store_false")
    args = parser.parse_args()
    if args.offline:
        offline()
    env = gym.make(ENV)
    spec = env.unwrapped.safety
    table = resolve_table(spec)
    pairs = record(args.calls)
    step = np.median(raw_step(args.calls))
    filters = {
        "robust CBF (exact QP)": SafetyFilter(spec).filter,
        "HJ switch (eq. 9.52)": HJSwitchFilter(spec, table).filter,
        "HJ value as CBF": HJBarrierFilter(spec, table).filter,
    }
    print(f"online: {args.calls} calls per filter; raw env.step median {step:.1f} us")
    print(
        f"{'filter':24s} {'median us':>10s} {'p99 us':>8s} {'intervened':>11s} {'x raw step':>11s}"
    )
    for name, fn in filters.items():
        fn(*pairs[0])  # warm
        times, frac = time_calls(fn, pairs)
        med = np.median(times)
        print(f"{name:24s} {med:10.1f} {np.percentile(times, 99):8.1f} {frac:11.1%} "
              f"{med / step:11.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
