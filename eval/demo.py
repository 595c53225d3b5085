"""``make demo``: a seeded rollout of each environment with its reference policy.

Prints a summary table and writes a short animation per environment::

    python -m eval.demo --out reports/demo --seed 0

(Later stages grow this into train + evaluate + report.)
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import gymnasium as gym
import numpy as np

import safe_envs
from safe_envs.nominal import ArmReachReaching, CruiseSpeedTracking

POLICIES = {
    "safe_envs/ArmReach-v0": ArmReachReaching,
    "safe_envs/AdaptiveCruise-v0": CruiseSpeedTracking,
}


def rollout(env_id: str, seed: int, frames_every: int) -> tuple[dict[str, float], list[np.ndarray]]:
    """Run one episode with the reference policy; return its summary and frames."""
    env = gym.make(env_id, render_mode="rgb_array")
    policy = POLICIES[env_id](env.unwrapped)
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    ret, cost, min_h, steps = 0.0, 0.0, np.inf, 0
    info: dict = {}
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        ret += reward
        cost += info["cost"]
        min_h = min(min_h, info["min_constraint"])
        steps += 1
        if steps % frames_every == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    env.close()
    summary = {
        "steps": steps,
        "return": ret,
        "violation_steps": cost,
        "min_constraint": float(min_h),
        "success_at_end": float(info["is_success"]),
    }
    return summary, frames


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("reports/demo"), help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    parser.add_argument("--frames-every", type=int, default=2, help="keep every k-th frame")
    args = parser.parse_args(argv)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import imageio.v2 as imageio

    args.out.mkdir(parents=True, exist_ok=True)
    print(f"safe-envs {safe_envs.__version__}: reference policies, no shield (seed {args.seed})")
    print(f"{'environment':32s} {'steps':>5s} {'return':>9s} {'viol.steps':>10s} {'min h':>9s}")
    for env_id in POLICIES:
        summary, frames = rollout(env_id, args.seed, args.frames_every)
        name = env_id.split("/")[-1].split("-")[0]
        path = args.out / f"{name}.gif"
        imageio.mimsave(path, frames, duration=1000 / 10, loop=0)
        print(
            f"{env_id:32s} {summary['steps']:5d} {summary['return']:9.2f} "
            f"{summary['violation_steps']:10.0f} {summary['min_constraint']:9.3f}   -> {path}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
