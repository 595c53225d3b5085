"""Safety-aware training logs: violations from the first step, shield activity, evaluations.

The numbers safe-RL papers report are the constraint violations the agent
*causes while learning*, so :class:`SafetyLogger` reads every step's
``info["cost"]`` and ``info["shield"]`` from the training envs and writes one
row per finished episode to ``episodes.csv`` (readable without SB3):

    timestep, env, return, length, cost, violation_steps, success,
    interventions, infeasible_steps, fallbacks, mean_correction

``return`` is the env's own episode return as SB3's ``Monitor`` records it:
before reward normalisation and without the shield's correction penalty, so
shielded and unshielded runs compare on the task's reward.

With ``status_every`` it also prints one status line per run at least that
often (the run's name, steps, the mean return of the last episodes, the
violation steps so far), flushed at once, so parallel workers show progress
while they train (``python -m eval.demo``, ``python -m train --seeds``).
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections import deque
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["EPISODE_FIELDS", "ResidualWarmup", "SafetyLogger"]

EPISODE_FIELDS = [
    "timestep",
    "env",
    "return",
    "length",
    "cost",
    "violation_steps",
    "success",
    "interventions",
    "infeasible_steps",
    "fallbacks",
    "mean_correction",
]


class SafetyLogger(BaseCallback):
    """Count violations, interventions and infeasible steps; write episodes and evaluations.

    Args:
        folder: the run folder (``episodes.csv``, ``evaluations.csv``, ``progress.json``).
        evaluate: ``evaluate(model) -> list[dict]`` called every ``eval_freq`` steps
            (rows appended to ``evaluations.csv``), or ``None``.
        eval_freq: environment steps between evaluations (``0``: never).
        status_every: seconds between status lines on stdout (``0``: none).
        name: the run's name in the status lines.
        total_steps: the training budget the status lines count towards.
    """

    def __init__(
        self,
        folder: Path,
        evaluate: Any = None,
        eval_freq: int = 0,
        status_every: float = 0.0,
        name: str = "",
        total_steps: int = 0,
    ) -> None:
        super().__init__(verbose=0)
        self.folder = Path(folder)
        self.evaluate = evaluate
        self.eval_freq = int(eval_freq)
        self.status_every = float(status_every)
        self.name = name or self.folder.name
        self.total_steps = int(total_steps)
        self._recent: deque[tuple[float, int]] = deque(maxlen=10)  # (return, success)
        self._last_status = 0.0
        self.totals = {
            "steps": 0,
            "violation_steps": 0,
            "episodes": 0,
            "episodes_with_violation": 0,
            "interventions": 0,
            "infeasible_steps": 0,
            "fallbacks": 0,
        }
        self._last_eval = 0
        self._file: Any = None
        self._writer: Any = None
        self._eval_file: Any = None
        self._eval_writer: Any = None
        self._start = 0.0
        self._last_write = -math.inf

    def _on_training_start(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        self._file = open(self.folder / "episodes.csv", "w", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=EPISODE_FIELDS)
        self._writer.writeheader()
        n = self.training_env.num_envs
        # plain lists: element updates of numpy arrays cost more than the shield itself
        keys = ("ret", "len", "cost", "viol", "int", "inf", "fb", "corr")
        self._acc: dict[str, list[float]] = {k: [0.0] * n for k in keys}
        self._start = self._last_status = time.perf_counter()
        if self.status_every > 0:
            self.status(f"training, {self.total_steps:,} steps")

    def status(self, what: str) -> None:
        """Print ``[name] what`` at once (the workers' stdout is the user's terminal)."""
        print(f"[{self.name}] {what}", flush=True)

    def status_line(self) -> str:
        """Steps, throughput, the last episodes' mean return and success, violations so far."""
        elapsed = time.perf_counter() - self._start
        steps = int(self.num_timesteps)
        done = f" ({steps / self.total_steps:.0%})" if self.total_steps else ""
        line = f"{steps:,}/{self.total_steps:,} steps{done}, {steps / max(elapsed, 1e-9):.0f}/s"
        if self._recent:
            ret = sum(r for r, _ in self._recent) / len(self._recent)
            success = sum(s for _, s in self._recent) / len(self._recent)
            line += f", last {len(self._recent)} episodes: return {ret:.1f}, success {success:.0%}"
        return line + f"; violation steps so far {self.totals['violation_steps']:,}"

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        dones = self.locals["dones"]
        rewards = self.locals["rewards"]
        acc = self._acc
        for i, info in enumerate(infos):
            cost = float(info.get("cost", 0.0))
            shield = info.get("shield")
            acc["ret"][i] += float(rewards[i])
            acc["len"][i] += 1
            acc["cost"][i] += cost
            acc["viol"][i] += cost > 0
            if shield is not None:
                acc["int"][i] += bool(shield["intervened"])
                acc["inf"][i] += not shield["feasible"]
                acc["fb"][i] += bool(shield["fallback_used"])
                corr = shield["correction_norm"]
                acc["corr"][i] += corr if math.isfinite(corr) else 0.0
            if dones[i]:
                self._finish_episode(i, info)
        self.totals["steps"] = int(self.num_timesteps)
        if self.status_every > 0:
            now = time.perf_counter()
            if now - self._last_status >= self.status_every:
                self._last_status = now
                self.status(self.status_line())
        if self.evaluate is not None and self.eval_freq > 0:
            if self.num_timesteps - self._last_eval >= self.eval_freq:
                self._last_eval = self.num_timesteps
                self._run_evaluation()
        return True

    def _finish_episode(self, i: int, info: dict[str, Any]) -> None:
        acc = self._acc
        length = int(acc["len"][i])
        episode = info.get("episode")  # Monitor's record: the raw return
        row = {
            "timestep": int(self.num_timesteps),
            "env": i,
            "return": float(episode["r"]) if episode else float(acc["ret"][i]),
            "length": length,
            "cost": float(acc["cost"][i]),
            "violation_steps": int(acc["viol"][i]),
            "success": int(bool(info.get("is_success", False))),
            "interventions": int(acc["int"][i]),
            "infeasible_steps": int(acc["inf"][i]),
            "fallbacks": int(acc["fb"][i]),
            "mean_correction": float(acc["corr"][i] / max(length, 1)),
        }
        self._writer.writerow(row)
        self._recent.append((row["return"], row["success"]))
        t = self.totals
        t["episodes"] += 1
        t["violation_steps"] += row["violation_steps"]
        t["episodes_with_violation"] += int(row["violation_steps"] > 0)
        t["interventions"] += row["interventions"]
        t["infeasible_steps"] += row["infeasible_steps"]
        t["fallbacks"] += row["fallbacks"]
        for key in acc:
            acc[key][i] = 0.0

    def _run_evaluation(self) -> None:
        rows = self.evaluate(self.model)
        if not rows:
            return
        if self._eval_writer is None:
            self._eval_file = open(self.folder / "evaluations.csv", "w", newline="")
            self._eval_writer = csv.DictWriter(self._eval_file, fieldnames=["timestep", *rows[0]])
            self._eval_writer.writeheader()
        for row in rows:
            self._eval_writer.writerow({"timestep": int(self.num_timesteps), **row})
        self._eval_file.flush()

    def _on_rollout_end(self) -> None:
        # off-policy algorithms end a "rollout" every step or few: write at most every 2 s
        now = time.perf_counter()
        if now - self._last_write >= 2.0:
            self._write_progress(now)

    def _write_progress(self, now: float) -> None:
        self._last_write = now
        if self._file is not None:
            self._file.flush()
        elapsed = now - self._start
        progress = {
            **self.totals,
            "wall_time_s": elapsed,
            "steps_per_s": self.num_timesteps / elapsed if elapsed > 0 else 0.0,
        }
        (self.folder / "progress.json").write_text(json.dumps(progress, indent=2))

    def _on_training_end(self) -> None:
        self._write_progress(time.perf_counter())
        if self.status_every > 0:
            self.status(f"trained: {self.status_line()}")
        for f in (self._file, self._eval_file):
            if f is not None:
                f.close()


class ResidualWarmup(BaseCallback):
    """Hold a residual agent's (zeroed) output layer still for the first ``steps`` steps.

    The critic learns the value of the base controller's neighbourhood (the
    agent explores with its noise around ``a = 0``) before the actor may move
    away from the base: a randomly initialised critic otherwise pulls the
    actor off a good base at once (the burn-in of residual RL, Johannink et
    al. 2019). The rest of the actor (its noise scale) trains from the start.

    Args:
        layer: the output layer (``torch.nn.Linear``) that
            :func:`train.run.start_residual_at_zero` zeroed.
        steps: environment steps before it trains.
    """

    def __init__(self, layer: Any, steps: int) -> None:
        super().__init__(verbose=0)
        self.layer, self.steps = layer, int(steps)
        self.released_at: int | None = None

    def _on_training_start(self) -> None:
        self.layer.requires_grad_(False)

    def _on_step(self) -> bool:
        if self.released_at is None and self.num_timesteps >= self.steps:
            self.layer.requires_grad_(True)
            self.released_at = int(self.num_timesteps)
        return True
