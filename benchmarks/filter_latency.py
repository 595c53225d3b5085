"""Safety-filter latency per call, against the raw env step measured in the same process.

    python benchmarks/filter_latency.py [--calls 20000] [--batch 4096]

For each env, (state, proposal) pairs are recorded from shielded rollouts of a
greedy reference policy and of a random policy (so the table mixes calls that
intervene and calls that do not), then every call is timed on its own.
Columns: median and p99 per call (us), the fraction of calls that intervened,
the median over the intervening calls only (those solve a QP), and the ratio
of the median to the median raw ``env.step`` (unwrapped, no shield). Rows:
the exact path (the default), the persistent-workspace Clarabel path, and a
fresh ``qpsolvers.solve_qp(..., solver="clarabel")`` call on the same QPs
(what a naive filter pays). Last, ``filter_batch`` throughput on
AdaptiveCruise states from shielded rollouts, with random proposals.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import gymnasium as gym
import numpy as np

import safe_envs  # noqa: F401
from wrappers import SafetyFilter

#: (row label, env id, env kwargs) of each benchmarked env
CASES = [
    ("ArmReach-v0 (3 joints, 1 obstacle)", "safe_envs/ArmReach-v0", {}),
    ("AdaptiveCruise-v0", "safe_envs/AdaptiveCruise-v0", {}),
    ("TorqueArmReach-v0 (3 links, 3 obst.)", "safe_envs/TorqueArmReach-v0", {"n_obstacles": 3}),
]


def record(env_id: str, calls: int, seed: int = 0, env_kwargs: dict | None = None):
    """(spec, x, u_ref) triples from shielded rollouts; one spec per episode.

    Alternate episodes follow the env's nominal policy and a random one.
    """
    env = gym.make(env_id, **(env_kwargs or {}))
    rng = np.random.default_rng(seed)
    out = []
    episode = 0
    while len(out) < calls:
        obs, _ = env.reset(seed=seed + episode)
        spec = env.unwrapped.safety
        shield = SafetyFilter(spec)
        greedy = env.unwrapped.nominal_policy()
        use_random = episode % 2 == 1
        episode += 1
        while True:
            x = env.unwrapped.state
            u = rng.uniform(-1, 1, env.action_space.shape) if use_random else greedy(obs)
            u = np.asarray(u, dtype=np.float64)
            out.append((spec, x, u))
            obs, _, terminated, truncated, _ = env.step(shield.filter(x, u).action)
            if terminated or truncated or len(out) >= calls:
                break
    return out


def time_calls(fn, items) -> np.ndarray:
    clock = time.perf_counter
    times = np.empty(len(items))
    for i, item in enumerate(items):
        t0 = clock()
        fn(*item)
        times[i] = clock() - t0
    return times


def raw_step_time(env_id: str, steps: int, env_kwargs: dict | None = None) -> np.ndarray:
    env = gym.make(env_id, **(env_kwargs or {})).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (steps,) + env.action_space.shape)
    clock = time.perf_counter
    times = np.empty(steps)
    for i, a in enumerate(actions):
        t0 = clock()
        _, _, terminated, _, _ = env.step(a)
        times[i] = clock() - t0
        if terminated:
            env.reset()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20_000)
    parser.add_argument("--naive-calls", type=int, default=1_000)
    parser.add_argument("--batch", type=int, default=4096)
    args = parser.parse_args()
    warnings.filterwarnings("ignore")  # qpsolvers' dense-to-sparse conversion notes
    print(f"safety filter latency, {os.cpu_count()} CPUs, {args.calls} calls per row\n")
    header = f"{'env':36s} {'path':28s} {'median us':>10s} {'p99 us':>9s} {'intervened':>10s}"
    header += f" {'median if int.':>13s} {'x env step':>10s}"
    print(header)
    print("-" * len(header))
    exact_median = {}
    for label, env_id, env_kwargs in CASES:
        items = record(env_id, args.calls, env_kwargs=env_kwargs)
        step = np.median(raw_step_time(env_id, args.calls, env_kwargs))
        filters = {
            solver: FilterCache(solver) for solver in ("exact", "clarabel")
        }  # built before timing, so construction is not timed
        for cache in filters.values():
            for spec, x, u in items:
                cache(spec, x, u)
        hit = np.array([filters["exact"](s, x, u).intervened for s, x, u in items])
        rows = []
        for name, solver in (
            ("exact (default)", "exact"),
            ("clarabel, reused workspace", "clarabel"),
        ):
            t = time_calls(filters[solver], items)
            rows.append((name, t, hit))
        naive_items = items[: args.naive_calls]
        rows.append(("qpsolvers.solve_qp (fresh)", naive_qpsolvers(naive_items, filters["exact"]),
                     hit[: args.naive_calls]))  # fmt: skip
        exact_median[env_id] = np.median(rows[0][1])
        for name, t, mask in rows:
            med, p99 = np.median(t), np.percentile(t, 99)
            med_hit = np.median(t[mask]) if mask.any() else float("nan")
            print(
                f"{label:36s} {name:28s} {med * 1e6:10.1f} {p99 * 1e6:9.1f} {mask.mean():10.1%} "
                f"{med_hit * 1e6:13.1f} {med / step:10.2f}"
            )
        print(f"{label:36s} {'raw env step (no shield)':28s} {step * 1e6:10.1f}")
        print()
    torque, arm = "safe_envs/TorqueArmReach-v0", "safe_envs/ArmReach-v0"
    if torque in exact_median and arm in exact_median:
        ratio = exact_median[torque] / exact_median[arm]
        print(f"TorqueArmReach / ArmReach exact-filter median, same run: {ratio:.2f}x\n")
    batch_throughput(args.batch)


class FilterCache:
    """``(spec, x, u) -> filter(x, u)`` with one SafetyFilter per spec (episode)."""

    def __init__(self, solver: str) -> None:
        self.solver = solver
        self.filters: dict[int, SafetyFilter] = {}

    def __call__(self, spec, x, u):
        """Filter ``u`` at ``x`` with the filter built for ``spec``."""
        f = self.filters.get(id(spec))
        if f is None:
            f = self.filters[id(spec)] = SafetyFilter(spec, solver=self.solver)
        return f.filter(x, u)


def naive_qpsolvers(items, exact: FilterCache) -> np.ndarray:
    """Time a fresh qpsolvers.solve_qp call on the QP each filter call builds."""
    import qpsolvers

    qps = []
    for spec, x, u in items:
        res = exact(spec, x, u)
        qps.append((np.eye(len(u)), -u, res.G, res.b, spec.action_low, spec.action_high))

    def solve(P, q, G, h, lb, ub):
        qpsolvers.solve_qp(P, q, G, h, lb=lb, ub=ub, solver="clarabel")

    return time_calls(solve, qps)


def batch_throughput(n: int, env_id: str = "safe_envs/AdaptiveCruise-v0") -> None:
    """``filter_batch`` on ``n`` states of shielded rollouts (certified) with random proposals."""
    items = record(env_id, n, seed=1)
    spec = items[0][0]
    X = np.array([x for s, x, _ in items if s is spec])  # one spec per batch
    rng = np.random.default_rng(0)
    U = rng.uniform(-1, 1, (len(X),) + spec.action_low.shape)
    f = SafetyFilter(spec)
    f.filter_batch(X, U)
    times = []
    for _ in range(50):
        t0 = time.perf_counter()
        out = f.filter_batch(X, U)
        times.append(time.perf_counter() - t0)
    med = float(np.median(times))
    print(
        f"filter_batch, {env_id.split('/')[-1]}, {len(X)} states: median {med * 1e3:.2f} ms per "
        f"batch = {len(X) / med / 1e6:.2f} M states/s ({out.intervened.mean():.0%} intervened)"
    )


if __name__ == "__main__":
    main()
