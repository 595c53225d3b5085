"""``make demo``: each environment with its greedy reference policy, without and with the shield.

Prints a summary table and writes, per environment, a side-by-side animation
(left: unshielded, right: behind the CBF safety filter)::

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
from eval.animation import save_animation, side_by_side
from safe_envs.nominal import ArmReachReaching, CruiseSpeedTracking

POLICIES = {
    "safe_envs/ArmReach-v0": (ArmReachReaching, {}),
    "safe_envs/AdaptiveCruise-v0": (CruiseSpeedTracking, {"lead_profile": "hard_braking"}),
}


def rollout(env_id: str, seed: int, shielded: bool, frames_every: int):
    """One episode of the reference policy; its summary and frames."""
    from wrappers import CBFSafetyWrapper

    policy_cls, kwargs = POLICIES[env_id]
    env = gym.make(env_id, render_mode="rgb_array", **kwargs)
    if shielded:
        env = CBFSafetyWrapper(env)
    policy = policy_cls(env.unwrapped)
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    summary = {"steps": 0, "return": 0.0, "violation_steps": 0, "min_h": np.inf, "interventions": 0}
    info: dict = {}
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        summary["steps"] += 1
        summary["return"] += float(reward)
        summary["violation_steps"] += int(info["cost"] > 0)
        summary["min_h"] = min(summary["min_h"], info["min_constraint"])
        summary["interventions"] += int(info.get("shield", {}).get("intervened", False))
        if summary["steps"] % frames_every == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    summary["success"] = bool(info["is_success"])
    env.close()
    return summary, frames


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("reports/demo"), help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    parser.add_argument("--frames-every", type=int, default=2, help="keep every k-th frame")
    args = parser.parse_args(argv)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"safe-envs {safe_envs.__version__}: greedy reference policies (seed {args.seed})\n")
    head = f"{'environment':28s} {'shield':7s} {'steps':>5s} {'return':>8s} {'viol.':>5s}"
    print(head + f" {'min h':>8s} {'interv.':>7s} {'success':>7s}")
    for env_id in POLICIES:
        runs = {}
        for shielded in (False, True):
            summary, frames = rollout(env_id, args.seed, shielded, args.frames_every)
            runs[shielded] = frames
            print(
                f"{env_id:28s} {'CBF' if shielded else 'none':7s} {summary['steps']:5d} "
                f"{summary['return']:8.2f} {summary['violation_steps']:5d} "
                f"{summary['min_h']:8.3f} {summary['interventions']:7d} "
                f"{str(summary['success']):>7s}"
            )
        name = env_id.split("/")[-1].split("-")[0]
        path = args.out / f"{name}_unshielded_vs_shielded.gif"
        frames = side_by_side(runs[False], runs[True], ("no shield", "CBF shield"))
        save_animation(frames, path)
        print(f"{'':28s} -> {path}  (left: no shield, right: CBF shield)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
